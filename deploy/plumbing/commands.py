"""The one shape of every command: exit codes, one-line errors, the Hydra and argparse mains.

Every console script (pyproject ``[project.scripts]``) is a ``cli.py`` whose ``main()`` is one
call of :func:`hydra_command` or :func:`argparse_command`; the logic lives in the packages. It
sits in deploy, the bottom layer, so that lumenseg and servo share it (deploy and servo never
import lumenseg); it imports nothing beyond the standard library until a Hydra command runs.

Exit codes (docs/contracts.md, "Exit codes"; the same for every command):

    0 done; 1 failed while running (a bug, a fault, the disk filling up); 2 bad input (file,
    key, value, a run folder locked by another run), found before anything was changed;
    3 servo ABORT (the loop stopped the robot: lost lumen, watchdog, signal).

An exception may carry its own code as the class attribute ``exit_code`` (e.g. servo's
``RigFault`` 2, ``CalibrationFailed`` 3); otherwise :func:`classify` maps it. Each failure prints
one line, ``<command>: error: <what>``, instead of a traceback; ``LUMENSEG_TRACEBACK=1`` shows it.
"""

from __future__ import annotations

import argparse
import importlib
import os
import re
import sys
import traceback
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import NoReturn

from deploy.plumbing.config import CONFIG_DIR
from deploy.plumbing.help_text import command_help
from deploy.plumbing.preflight import flags_first, launcher_hint, preflight
from deploy.plumbing.runlock import LOCK_NAME

DONE, FAILED, BAD_INPUT, ABORTED = 0, 1, 2, 3


def one_line(e: BaseException) -> str:
    """The message of ``e`` on one line (a DataLoader worker's embedded traceback reduced to
    its last line, which names the original error)."""
    text = str(e).strip() or type(e).__name__
    lines = [ln.strip() for ln in text.splitlines() if ln.strip()]
    if len(lines) > 1 and "Traceback" in text:
        return f"{lines[0]} {lines[-1]}"
    return " ".join(lines)


def classify(e: BaseException) -> tuple[int, str]:
    """(exit code, one-line message) for an exception raised by a command."""
    code = getattr(type(e), "exit_code", None)
    if isinstance(code, int):
        return code, one_line(e)
    if isinstance(e, (ValueError, FileNotFoundError, NotADirectoryError)):
        return BAD_INPUT, one_line(e)
    if isinstance(e, PermissionError):
        return BAD_INPUT, f"{e.filename}: permission denied (cannot write there)"
    if isinstance(e, OSError):
        where = f"{e.filename}: " if e.filename else ""
        return FAILED, f"{where}{e.strerror or one_line(e)}"
    msg = one_line(e)
    if isinstance(e, RuntimeError) and ("unexpected pos" in msg or "file write failed" in msg):
        return FAILED, f"writing a file failed (disk full?): {msg}"
    return FAILED, f"{type(e).__name__}: {msg}"


def error(prog: str, msg: str) -> None:
    """Print the one-line error of a command on stderr."""
    print(f"{prog}: error: {msg}", file=sys.stderr, flush=True)


def run_command(prog: str, fn: Callable[..., object], *args: object) -> int:
    """Call ``fn(*args)``: its result if that is an exit code (an int), else 0; an exception is
    printed as one line and becomes the exit code of :func:`classify`. KeyboardInterrupt and
    SystemExit pass through."""
    try:
        result = fn(*args)
    except Exception as e:  # every failure becomes one line and an exit code
        code, msg = classify(e)
        if os.environ.get("LUMENSEG_TRACEBACK"):
            traceback.print_exc()
        if "worker" in str(e).lower() and "DataLoader" in str(e):
            msg = f"a DataLoader worker failed: {msg}"
        error(prog, msg)
        return code
    return result if isinstance(result, int) and not isinstance(result, bool) else DONE


def check_runs_dir_arg(prog: str, argv: Sequence[str], key: str = "runs_dir",
                       default: str = "runs") -> None:
    """Exit 2 with one line when the ``runs_dir=`` of the command line cannot be written.

    Hydra creates its log folder under runs_dir before our code runs, and reports a failure
    there as a traceback; this check runs first. The nearest existing ancestor must be a
    folder in which a folder can be created (tried: an empty probe folder, removed at once).
    """
    val = default
    for a in argv[1:]:
        k, sep, v = a.partition("=")
        if sep and k.lstrip("+") == key:
            val = v
    p = Path(val).absolute()
    while not p.exists() and p != p.parent:
        p = p.parent
    why = ""
    if not p.is_dir():
        why = f"{p} is not a folder"
    elif not os.access(p, os.W_OK | os.X_OK):
        why = f"{p} is not writable"
    else:  # os.access says yes to root everywhere (/proc, a read-only mount): try it
        import tempfile

        try:
            os.rmdir(tempfile.mkdtemp(prefix=".lumenseg-probe-", dir=p))
        except OSError as e:
            why = f"a folder cannot be created in {p}: {e.strerror or e}"
    if why:
        error(prog, f"{key}={val}: cannot create the run folder there ({why})")
        raise SystemExit(BAD_INPUT)


def _override_key(arg: str) -> str | None:
    k, sep, _ = arg.partition("=")
    return k.lstrip("+~") if sep and not arg.startswith("-") else None


def config_error(prog: str, e: BaseException) -> str:
    """One line for an error of Hydra's composition (an unknown key, a missing group option,
    an override that does not parse), naming the key."""
    text = str(e)
    cause = str(e.__cause__ or "")
    hint = f"(`{prog} --help` lists the keys)"
    m = re.search(r"Could not override '([^']+)'", text)
    if m and "not in struct" in cause:
        full = re.search(r"full_key: (\S+)", cause)  # a key inside a mapping value ({a: 1})
        key = full.group(1) if full else m.group(1)
        return f"unknown key '{key}' {hint}; +{key}=VALUE adds a new one"
    if m:
        return f"'{m.group(1)}': not a key or config group of this command {hint}"
    m = re.search(r"Could not find '([^']+)/([^']+)'", text)
    if m:
        opts = re.findall(r"^\t(\S+)$", text, flags=re.M)
        expected = f"; expected one of {', '.join(opts)}" if opts else ""
        return f"{m.group(1)}={m.group(2)}: no such option of config group '{m.group(1)}'{expected}"
    return f"{one_line(e)} {hint}"


def _resolve(task: Callable[..., object] | str) -> Callable[..., object]:
    """``task`` itself, or the function named ``"package.module:function"`` (imported only when
    the command runs, so that --help and a bad key answer without importing torch)."""
    if callable(task):
        return task
    module, _, name = task.partition(":")
    return getattr(importlib.import_module(module), name)


def hydra_command(prog: str, config_name: str, task: Callable[..., object] | str, *,
                  argv_hook: Callable[[list[str]], list[str]] | None = None,
                  renamed: Mapping[str, str] | None = None,
                  check: Callable[..., object] | str | None = None) -> None:
    """Run ``task(cfg)`` (a function or ``"module:function"``) on configs/<config_name>.yaml
    composed with the command line; return when it succeeded, else exit with its exit code
    (:func:`run_command`).

    Before Hydra starts: ``argv_hook`` may rewrite the command line (e.g. lumenseg-cv adds
    --multirun), a key of ``renamed`` is refused with its new name (exit 2), ``runs_dir`` must be
    writable, and ``hydra.job.name`` is the command's name (Hydra's logs:
    runs/<name>/.hydra/<command>/). A key, group option or override Hydra cannot compose is
    one line naming it and exit 2, instead of Hydra's traceback and exit 1. Hydra's flags may
    stand anywhere; the composed config is checked first (deploy.plumbing.preflight: each value
    against its default's type, a launcher's plugin, then ``check(cfg)``, a function or
    ``"module:function"`` raising ValueError), so bad input found there writes nothing. A run
    that still ends with exit 2 removes its Hydra log folder (:func:`remove_hydra_output`).
    """
    argv = list(sys.argv)
    argv[0] = prog
    if argv_hook is not None:
        argv = argv_hook(argv)
    for a in argv[1:]:
        k = _override_key(a)
        if renamed and k in renamed:
            error(prog, f"{a}: the key is {renamed[k]}= now ({k}= is a config group of other "
                        f"commands; the shorthand was removed)")
            raise SystemExit(BAD_INPUT)
    check_runs_dir_arg(prog, argv)
    argv = flags_first(argv)
    if any(a in ("--help", "-h") for a in argv[1:]):
        print_help(prog, config_name, argv)
        return
    try:
        preflight(CONFIG_DIR, config_name, argv, _resolve(check) if check is not None else None)
    except Exception as e:  # bad input found before Hydra writes anything: one line, its code
        code, msg = classify(e)
        if os.environ.get("LUMENSEG_TRACEBACK"):
            traceback.print_exc()
        error(prog, msg)
        raise SystemExit(code) from None
    keys = [_override_key(a) for a in argv]
    if "hydra.job.name" not in keys:  # after the flags, beside the other overrides
        at = next((i for i, k in enumerate(keys) if i and k), len(argv))
        argv.insert(at, f"hydra.job.name={prog}")

    import hydra

    previous = os.environ.get("HYDRA_FULL_ERROR")

    @hydra.main(version_base="1.3", config_path=str(CONFIG_DIR), config_name=config_name)
    def _main(cfg) -> None:
        _restore("HYDRA_FULL_ERROR", previous)  # the task's own subprocesses see the user's value
        code = run_command(prog, lambda c: _resolve(task)(c), cfg)
        if code == BAD_INPUT:
            remove_hydra_output(cfg)
        if code:
            sys.exit(code)

    sys.argv = argv
    os.environ["HYDRA_FULL_ERROR"] = "1"  # Hydra raises its errors instead of printing them
    try:
        _main()
    except Exception as e:  # composition errors: one line, exit 2
        from hydra.errors import HydraException
        from omegaconf.errors import OmegaConfBaseException

        if os.environ.get("LUMENSEG_TRACEBACK"):
            traceback.print_exc()
        if isinstance(e, (HydraException, OmegaConfBaseException)):
            code, msg = BAD_INPUT, launcher_hint(f"{e} {e.__cause__ or ''}") or config_error(prog, e)
        else:
            code, msg = classify(e)
        error(prog, msg)
        raise SystemExit(code) from None
    finally:
        _restore("HYDRA_FULL_ERROR", previous)


def remove_hydra_output(cfg) -> None:
    """Remove this job's Hydra log folder (``runs/<name>/.hydra/<command>/<time>``, or
    ``<out>/.hydra/...``) and the folders above it, up to ``runs_dir`` (or ``out``), that are then
    empty or hold only an empty (released) ``.lock``: a run refused for bad input leaves nothing
    behind (its one-line error says why)."""
    import shutil

    from hydra.core.hydra_config import HydraConfig

    try:
        out = Path(HydraConfig.get().runtime.output_dir).absolute()
        roots = [Path(str(cfg.get(k))).absolute() for k in ("runs_dir", "out") if cfg.get(k)]
    except Exception:  # not a Hydra job (tests calling the task directly)
        return
    roots = [r for r in roots if r in out.parents]
    if not roots:
        return
    shutil.rmtree(out, ignore_errors=True)
    cwd = Path.cwd().absolute()
    d = out.parent
    while any(d == r or r in d.parents for r in roots) and d != cwd and d not in cwd.parents:
        try:
            left = list(d.iterdir())
            if [p.name for p in left] == [LOCK_NAME] and left[0].stat().st_size == 0:
                left[0].unlink()
            d.rmdir()  # only when empty
        except OSError:
            break
        d = d.parent


def print_help(prog: str, config_name: str, argv: Sequence[str]) -> None:
    """``--help``: every key of the composed config with its default and its one-line meaning
    (the comment beside it in configs/*.yaml, deploy.plumbing.help_text)."""
    print(command_help(prog, config_name, argv))


def _restore(name: str, value: str | None) -> None:
    if value is None:
        os.environ.pop(name, None)
    else:
        os.environ[name] = value


class ArgumentParser(argparse.ArgumentParser):
    """argparse with the exit-code table: a bad option or value is one line
    ``<prog>: error: <what>`` and exit 2 (plain argparse prints the usage first)."""

    def error(self, message: str) -> NoReturn:
        error(self.prog, f"{message} (`{self.prog} --help` lists the options)")
        raise SystemExit(BAD_INPUT)


def argparse_command(parser: argparse.ArgumentParser,
                     task: Callable[[argparse.Namespace], object] | str,
                     argv: Sequence[str] | None = None) -> int:
    """Parse ``argv`` with ``parser`` (an :class:`ArgumentParser`), then the exit code of
    ``task(args)`` (:func:`run_command`)."""
    args = parser.parse_args(argv)
    return run_command(parser.prog, lambda a: _resolve(task)(a), args)
