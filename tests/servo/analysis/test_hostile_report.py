"""Hostile report folders (issue 31, docs/contracts.md "Hostile inputs"): ``task=report`` refuses
telemetry and folder files it cannot parse - exit 2, one line naming the file and its line,
column or key - before anything is written; its results.json is strict JSON. Each folder is a
small hand-written centring experiment built here."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from deploy.plumbing.commands import run_command
from servo.analysis.report import run_report
from servo.analysis.results_json import write_results_json
from servo.experiments.shards import merge_results
from servo.loop.telemetry import COLUMNS

ROOT = Path(__file__).resolve().parents[3]
TRIAL = "oracle_paper_A_0.csv"
COLS = [*COLUMNS, "e_mm", "indent_mm"]  # a sim rig's wall columns (no wall data here: '')


def _rows(n: int = 40) -> list[dict]:
    """A centring trial: 3 calibration rows, then the offset (rx, ry) decays to the centre."""
    rows = []
    for i in range(n):
        a = np.exp(-0.15 * max(i - 3, 0))
        r = {c: "" for c in COLS}
        r.update(t=f"{0.1 * i:.6g}", state="CALIBRATE" if i < 3 else ("DONE" if i == n - 1
                                                                        else "SERVO"),
                 q1="0", q2="0", q3="0", rx=f"{20 * a:.6g}", ry=f"{-10 * a:.6g}",
                 rho=f"{np.hypot(20 * a, 10 * a):.6g}", tip_x="0", tip_y="0", tip_z="0",
                 event="end: timeout" if i == n - 1 else "")
        rows.append(r)
    return rows


def _csv(rows: list[dict], columns=COLS) -> str:
    return "\n".join([",".join(columns)] + [",".join(str(r.get(c, "")) for c in columns)
                                            for r in rows]) + "\n"


def experiment(tmp: Path, rows=None, text: str | None = None, files: dict | None = None,
               results=True) -> Path:
    """An experiment folder: telemetry/<TRIAL> (``rows`` or raw ``text``), results.json naming
    the task (unless ``results`` is False), and ``files`` {name: text} beside them."""
    base = tmp / "exp"
    (base / "telemetry").mkdir(parents=True)
    (base / "telemetry" / TRIAL).write_text(text if text is not None else _csv(rows or _rows()))
    if results:
        (base / "results.json").write_text(json.dumps({"task": "centering", "frame_wh": [64, 48]}))
    for name, t in (files or {}).items():
        (base / name).write_text(t)
    return base


def _edit(line: int, fn):
    """The trial's CSV with line ``line`` (1 = header) replaced by ``fn(line text)``."""
    lines = _csv(_rows()).splitlines()
    lines[line - 1] = fn(lines[line - 1])
    return "\n".join(lines) + "\n"


def _set(line: int, column: str, value: str):
    i = COLS.index(column)
    return _edit(line, lambda s: ",".join(value if k == i else v
                                          for k, v in enumerate(s.split(","))))


ROWS = [
    ("abc-in-tip_x", lambda t: experiment(t, text=_set(5, "tip_x", "abc")),
     [TRIAL, "line 5 column 'tip_x'", "'abc' is not a number"]),
    ("row-with-extra-fields", lambda t: experiment(t, text=_edit(6, lambda s: s + ",1,2")),
     [TRIAL, "line 6", f"{len(COLS) + 2} field(s), the header has {len(COLS)}"]),
    ("short-row", lambda t: experiment(t, text=_edit(7, lambda s: s.rsplit(",", 3)[0])),
     [TRIAL, "line 7", f"{len(COLS) - 3} field(s)"]),
    ("huge-field", lambda t: experiment(t, text=_set(4, "rx", "9" * 300_000)),
     [TRIAL, "line 4", "field larger than field limit"]),
    ("no-t-column", lambda t: experiment(t, text=_csv(_rows(), [c for c in COLS if c != "t"])),
     [TRIAL, "no 't' column"]),
    ("t-not-finite", lambda t: experiment(t, text=_set(3, "t", "inf")),
     [TRIAL, "line 3 column 't'", "finite"]),
    ("no-q3-and-no-task", lambda t: experiment(
        t, text=_csv(_rows(), [c for c in COLS if c != "q3"]), results=False),
     [TRIAL, "no 'q3' values", "cannot tell centring from navigation"]),
    ("centring-without-rho", lambda t: experiment(
        t, text=_csv(_rows(), [c for c in COLS if c != "rho"])),
     [TRIAL, "no 'rho' column"]),
    ("results-json-a-list", lambda t: experiment(t, results=False, files={"results.json": "[1]"}),
     ["exp/results.json", "expected a mapping", "list"]),
    ("results-json-not-json", lambda t: experiment(t, results=False,
                                                   files={"results.json": "{task: nav"}),
     ["exp/results.json", "cannot parse it"]),
    ("results-json-groups-not-a-list", lambda t: experiment(
        t, results=False, files={"results.json": '{"task": "centering", "groups": 3}'}),
     ["exp/results.json", "key 'groups' must be a list"]),
    ("config-yaml-a-list", lambda t: experiment(t, files={"config.yaml": "- 1\n- 2\n"}),
     ["exp/config.yaml", "expected a mapping"]),
    ("config-yaml-invalid", lambda t: experiment(t, files={"config.yaml": "rig: [1, 2\n"}),
     ["exp/config.yaml", "cannot parse it"]),
    ("config-yaml-rig-a-string", lambda t: experiment(t, files={"config.yaml": "rig: x\n"}),
     ["exp/config.yaml", "key 'rig' must be a mapping"]),
    ("registration-json-not-json", lambda t: experiment(t, files={"registration.json": "{"}),
     ["exp/registration.json", "cannot parse it"]),
    ("registration-paths-a-list", lambda t: experiment(
        t, files={"registration.json": '{"paths": [1]}'}),
     ["exp/registration.json", "key 'paths' must be a mapping"]),
    ("registration-entry-incomplete", lambda t: experiment(
        t, files={"registration.json": '{"paths": {"A": {"R": 1}}}'}),
     ["exp/registration.json", "key paths.A", "'model_path' and 'goal_mm'"]),
]


def _tree(root: Path) -> set[str]:
    return {str(p.relative_to(root)) for p in root.rglob("*")}


def _plain(base: Path, out: Path) -> dict:
    return {"runs": str(base), "out_dir": str(out), "rig": {}, "rig_metrics": {}}


@pytest.mark.parametrize("row_id,build,needles", ROWS, ids=[r[0] for r in ROWS])
def test_hostile_report_folder_is_refused(tmp_path, capsys, row_id, build, needles):
    base = build(tmp_path)
    before = _tree(tmp_path)
    rc = run_command("lumenseg-servo", run_report, _plain(base, tmp_path / "out"),
                     lambda *a: None)
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1, err
    for n in needles:
        assert n in err[0], (n, err[0])
    assert _tree(tmp_path) == before  # no report folder, nothing beside it


def test_a_huge_field_is_refused_within_a_memory_bound(tmp_path):
    """A 16 MB field (the issue's was 50 MB; written here, removed with tmp_path) in a subprocess
    limited to 600 MB of address space; its peak RSS stays under 300 MB."""
    base = experiment(tmp_path, text=_set(4, "rx", "9" * (16 << 20)))
    code = ("import json, resource, sys\n"
            "resource.setrlimit(resource.RLIMIT_AS, (600 << 20, 600 << 20))\n"
            "from deploy.plumbing.commands import run_command\n"
            "from servo.analysis.report import run_report\n"
            "rc = run_command('lumenseg-servo', run_report, json.loads(sys.argv[1]), print)\n"
            "hwm = [ln for ln in open('/proc/self/status') if ln.startswith('VmHWM')]\n"
            "print('peak_mb', int(hwm[0].split()[1]) / 1024)\n"
            "sys.exit(rc)\n")
    env = {**os.environ, "PYTHONPATH": str(ROOT), "OMP_NUM_THREADS": "1"}
    p = subprocess.run([sys.executable, "-c", code, json.dumps(_plain(base, tmp_path / "out"))],
                       capture_output=True, text=True, env=env, timeout=60)
    assert p.returncode == 2, p.stderr
    assert "line 4" in p.stderr and "field larger than field limit" in p.stderr
    peak = float(p.stdout.split("peak_mb")[-1])
    assert peak < 300, peak
    assert not (tmp_path / "out").exists()


def test_results_json_is_strict_json_with_null_reasons(tmp_path, monkeypatch):
    import servo.analysis.tables as tables

    monkeypatch.setattr(tables, "write_figures", lambda *a: [])  # the figure is not tested here
    base = experiment(tmp_path)
    out = tmp_path / "out"
    res = run_report(_plain(base, out), log=lambda *a: None)
    assert np.isnan(res["trials"][0]["worst_bound_mm"])  # no wall data in this telemetry

    def refuse(c):
        raise AssertionError(f"non-strict JSON constant {c}")

    text = (out / "results.json").read_text()
    written = json.loads(text, parse_constant=refuse)
    assert written["trials"][0]["worst_bound_mm"] is None
    assert "trials[0].worst_bound_mm" in written["null_reasons"]
    assert written["groups"][0]["n"] == 1 and written["task"] == "centering"
    assert written["trials"][0]["rt"] > 0 and "metrics_error" not in written["trials"][0]
    assert (out / "table.md").is_file()


def test_experiment_results_are_strict_and_merge_back(tmp_path):
    """The experiments write results.json the same way (servo.analysis.results_json), and
    merging such files (nulls where NaN was) gives the same summary."""
    rows = [{"trial": f"t{k}", "detector": "oracle", "variant": "paper", "path": "A",
             "telemetry": f"t{k}.csv", "sse": s, "rt": float("nan"), "st": 1.0, "os_x": 0.0,
             "os_y": 0.0, "os_x_rho": 0.0, "os_y_rho": 0.0, "worst_bound_mm": b}
            for k, (s, b) in enumerate([(1.0, float("nan")), (3.0, -1.0)])]
    written = write_results_json(tmp_path / "a" / "results.json",
                                 {"task": "centering", "trials": rows, "frame_wh": [64, 48]})
    assert written["null_reasons"] == {
        "trials[0].rt": "nan (not computable from this telemetry)",
        "trials[0].worst_bound_mm": "nan (not computable from this telemetry)",
        "trials[1].rt": "nan (not computable from this telemetry)"}
    res = merge_results([tmp_path / "a" / "results.json"], tmp_path / "m")
    g = res["groups"][0]
    assert g["sse"]["mean"] == 2.0 and g["rt"]["n"] == 0 and res["wall_bound"]["worst_mm"] == -1.0
    json.loads((tmp_path / "m" / "results.json").read_text(),
               parse_constant=lambda c: (_ for _ in ()).throw(AssertionError(c)))
