"""Fault injection for the training side, as a table (MONAI-style): each row is a fault, the
input that produces it, the exit code and message fragment expected from ``lumenseg-train``,
and what must still be intact afterwards (the dataset unchanged, no run files written)."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest

from lumenseg.data.check import dataset_fingerprint
from lumenseg.training.cli import main

pytestmark = pytest.mark.cli  # the fault table runs lumenseg-train's main (`make test-fast` skips them)

ROOT = Path(__file__).resolve().parents[2]
TINY = ["data.image_size=32", "model.filters=[4,8]", "data.workers=0", "train.batch_size=4",
        "train.progress=false", "threads=1", "name=t", "train.max_epochs=1"]


def _img(ds: Path, case: str = "case01", i: int = 2) -> Path:
    return ds / case / "images" / f"{i:06d}.png"


def _mask(ds: Path, case: str = "case01", i: int = 2) -> Path:
    return ds / case / "masks" / f"{i:06d}.png"


def _meta(ds: Path, **kv) -> None:
    p = ds / "dataset.json"
    m = json.loads(p.read_text())
    m.update(kv)
    p.write_text(json.dumps(m))


def _red_mask(ds: Path) -> None:
    m = cv2.imread(str(_mask(ds)), cv2.IMREAD_GRAYSCALE)
    rgb = np.zeros((*m.shape, 3), np.uint8)
    rgb[..., 2] = m                      # lumen painted red (BGR): reads as empty in channel 0
    cv2.imwrite(str(_mask(ds)), rgb)


def _mixed_mask(ds: Path) -> None:
    m = np.zeros((32, 32), np.uint8)
    m[:4], m[4:8] = 1, 255
    cv2.imwrite(str(_mask(ds)), m)


def _one_frame_case(ds: Path) -> None:
    for i in range(1, 8):
        _img(ds, "case00", i).unlink()
        _mask(ds, "case00", i).unlink()


def _uppercase(ds: Path) -> None:
    for p in (_img(ds), _mask(ds)):
        p.rename(p.with_suffix(".PNG"))


def _empty(ds: Path) -> None:
    for c in json.loads((ds / "dataset.json").read_text())["cases"]:
        shutil.rmtree(ds / c)
    _meta(ds, cases=[])


def _traversal(ds: Path) -> None:
    m = json.loads((ds / "dataset.json").read_text())
    _meta(ds, cases=[*m["cases"][:-1], "../../x"])


# fault, damage to a copy of the toy dataset, extra overrides, exit code, message fragment
FAULTS = [
    ("mask of the wrong size", lambda d: cv2.imwrite(str(_mask(d)), np.zeros((16, 32), np.uint8)),
     [], 2, "differs from its image"),
    ("non-binary mask", lambda d: cv2.imwrite(str(_mask(d)), np.full((32, 32), 7, np.uint8)),
     [], 2, "not binary: values [7]"),
    ("mask mixing 0/1 and 0/255", _mixed_mask, [], 2, "values [0, 1, 255]"),
    ("16-bit image", lambda d: cv2.imwrite(str(_img(d)), np.zeros((32, 32, 3), np.uint16)),
     [], 2, "8-bit 3-channel"),
    ("grayscale image", lambda d: cv2.imwrite(str(_img(d)), np.zeros((32, 32), np.uint8)),
     [], 2, "8-bit 3-channel"),
    ("gap in the frame indices", lambda d: (_img(d).unlink(), _mask(d).unlink()),
     [], 2, "gap in frame indices"),
    ("MF on a one-frame case", _one_frame_case, ["model=mf"], 2, "three-frame (MF) window"),
    ("RGB mask painted red", _red_mask, [], 2, "non-grey pixels"),
    ("upper-case .PNG", _uppercase, [], 2, "must be lower-case"),
    ("test_cases: 3", lambda d: _meta(d, test_cases=3), [], 2, "'test_cases' must be a list"),
    ("test_cases: a string", lambda d: _meta(d, test_cases="case01"), [], 2,
     "'test_cases' must be a list"),
    ("empty dataset", _empty, [], 2, "empty dataset"),
    ("case name ../../x", _traversal, [], 2, "must be a plain folder name"),
    ("format_version 99", lambda d: _meta(d, format_version=99), [], 2,
     "format_version 99 is not supported"),
    ("train.lr=abc", None, ["train.lr=abc"], 2, "train.lr=abc: expected a number for train.lr"),
    ("train.lr=-1", None, ["train.lr=-1"], 2, "train.lr=-1: expected > 0"),
    ("data.image_size=0", None, ["data.image_size=0"], 2, "data.image_size=0: expected >= 1"),
    ("data.image_size=30", None, ["data.image_size=30"], 2, "multiples of 4 px"),
    ("train.max_epochs=0", None, ["train.max_epochs=0"], 2, "train.max_epochs=0: expected >= 1"),
    ("data.mask_resize=cubic", None, ["data.mask_resize=cubic"], 2,
     "data.mask_resize='cubic': expected one of nearest, area"),
]


def _run(argv: list[str], monkeypatch) -> int:
    monkeypatch.setattr(sys, "argv", ["lumenseg-train", *argv])
    try:
        main()
    except SystemExit as e:
        return int(e.code or 0)
    return 0


@pytest.mark.parametrize("fault, damage, extra, code, fragment", FAULTS, ids=[f[0] for f in FAULTS])
def test_training_refuses_bad_input(fault, damage, extra, code, fragment, toy_root, tmp_path,
                                    monkeypatch, capsys) -> None:
    ds = tmp_path / "ds"
    shutil.copytree(toy_root, ds)
    if damage is not None:
        damage(ds)
    before = dataset_fingerprint(ds)
    runs = tmp_path / "runs"
    assert _run([f"data.root={ds}", f"runs_dir={runs}", *TINY, *extra], monkeypatch) == code
    err = capsys.readouterr().err.strip().splitlines()
    assert err and err[-1].startswith("lumenseg-train: error:") and fragment in err[-1], err
    assert "Traceback" not in "\n".join(err)
    # intact: the dataset is untouched, and nothing but the lock file was written for the run
    assert dataset_fingerprint(ds) == before
    written = [p for p in runs.rglob("*") if p.is_file() and ".hydra" not in p.parts
               and ".cache" not in p.parts and p.name != ".lock"]
    assert written == []


HOLD = ("import sys, time; from deploy.plumbing.runlock import run_lock\n"
        "with run_lock(sys.argv[1]):\n    print('locked', flush=True); time.sleep(60)\n")


def test_second_training_on_the_same_run_folder_exits_2(toy_root, tmp_path, monkeypatch,
                                                        capsys) -> None:
    """Two trainings with one name= (issue 14.1): the second is refused, naming the holder,
    and the first one's folder is left as it was."""
    runs = tmp_path / "runs"
    run_dir = runs / "t" / "sf" / "final"
    holder = subprocess.Popen([sys.executable, "-c", HOLD, str(run_dir)], stdout=subprocess.PIPE,
                              text=True, env={**os.environ, "PYTHONPATH": str(ROOT)})
    try:
        assert holder.stdout.readline().strip() == "locked"
        code = _run([f"data.root={toy_root}", f"runs_dir={runs}", *TINY], monkeypatch)
        err = capsys.readouterr().err
        assert code == 2 and f"in use by pid {holder.pid}" in err and str(run_dir) in err
        assert sorted(p.name for p in run_dir.iterdir()) == [".lock"]
    finally:
        holder.kill()
        holder.wait()


def test_unwritable_runs_dir_is_one_line(toy_root, tmp_path, monkeypatch, capsys) -> None:
    f = tmp_path / "file"
    f.write_text("")
    assert _run([f"data.root={toy_root}", f"runs_dir={f / 'runs'}", *TINY], monkeypatch) == 2
    err = capsys.readouterr().err
    assert "runs_dir=" in err and "not a folder" in err and "Traceback" not in err


def test_disk_full_while_saving_is_exit_1_one_line(toy_root, tmp_path, monkeypatch,
                                                   capsys) -> None:
    import lumenseg.training.loop as loop

    def full(*a, **k):
        raise RuntimeError("[enforce fail at inline_container.cc:603] . unexpected pos 64 vs 0")

    monkeypatch.setattr(loop, "save_checkpoint", full)
    assert _run([f"data.root={toy_root}", f"runs_dir={tmp_path / 'runs'}", *TINY],
                monkeypatch) == 1
    err = capsys.readouterr().err
    assert "disk full?" in err and "Traceback" not in err


def test_dataset_check_is_cached(toy_root, tmp_path, monkeypatch) -> None:
    import lumenseg.data.check as check

    calls = []
    real = check.check_dataset
    monkeypatch.setattr(check, "check_dataset", lambda *a, **k: calls.append(a) or real(*a, **k))
    monkeypatch.setattr(check, "_PASSED", {})
    cache = tmp_path / "cache"
    check.require_valid(toy_root, 3, cache)
    check.require_valid(toy_root, 3, cache)
    monkeypatch.setattr(check, "_PASSED", {})      # a new process: the cache file answers
    check.require_valid(toy_root, 3, cache)
    assert len(calls) == 1


@pytest.mark.slow
def test_non_square_input_trains(toy_root, tmp_path, monkeypatch) -> None:
    """data.image_size=[32,48] (issue 14.6): rot90 is skipped for non-square inputs."""
    runs = tmp_path / "runs"
    assert _run([f"data.root={toy_root}", f"runs_dir={runs}", *TINY, "data.image_size=[32,48]"],
                monkeypatch) == 0
    assert (runs / "t" / "sf" / "final" / "checkpoint_final.pt").is_file()
