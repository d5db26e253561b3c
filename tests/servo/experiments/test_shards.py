"""A table's trials in shards (issue 27): independent, resumable jobs in one folder whose merge
is byte for byte the results of one run; task=report of either folder is the same too."""

import os

import pytest

from deploy.plumbing.config import plain_config
from servo.analysis.report import _split_trial
from servo.experiments.bench import run_task
from servo.experiments.shards import config_digest, trial_range
from servo.tasks import servo_main
from tests.conftest import compose

TINY = ["rig.camera.width=40", "rig.camera.height=30", "detector=oracle", "experiments.workers=1",
        "task=navigation", "experiments.paths=[A,B]", "experiments.max_time_s=1.5"]


def _cfg(root, *over):
    return compose("servo", f"runs_dir={root}", "name=t", *TINY, *over)


def _out(root):
    return root / "t" / "servo" / "navigation"


def test_trial_range_of_a_shard():
    assert list(trial_range({"first_trial": 0, "shard_trials": 2}, 5)) == [0, 1]
    assert list(trial_range({"first_trial": 4, "shard_trials": 2}, 5)) == [4]
    assert list(trial_range({"first_trial": 5, "shard_trials": 2}, 5)) == []
    assert list(trial_range({"first_trial": 3, "shard_trials": None}, 2)) == [3, 4]  # as before
    with pytest.raises(ValueError, match="shard_trials"):
        trial_range({"shard_trials": 0}, 5)


def test_digest_ignores_which_trials_and_where_not_what():
    a = plain_config(_cfg("/x"))
    b = plain_config(_cfg("/y", "experiments.first_trial=3", "experiments.shard_trials=2"))
    c = plain_config(_cfg("/x", "rig.tracker_noise_mm=0.1"))
    assert config_digest(a) == config_digest(b) != config_digest(c)


@pytest.mark.slow
def test_two_shards_merge_to_one_run_byte_for_byte(tmp_path, monkeypatch):
    one, two = tmp_path / "one", tmp_path / "two"
    run_task(_cfg(one, "experiments.trials=2"))
    # two shards, the second first (order does not matter), in one folder
    for k0 in (1, 0):
        run_task(_cfg(two, "experiments.trials=2", f"experiments.first_trial={k0}",
                      "experiments.shard_trials=1"))
    for f in ("results.json", "table.md"):
        assert (_out(one) / f).read_bytes() == (_out(two) / f).read_bytes(), f
    # resumable: the same shard again runs nothing (its rows are there), same bytes
    tel = _out(two) / "telemetry" / "oracle_paper_A_01.csv"
    mtime = os.stat(tel).st_mtime_ns
    assert servo_main(_cfg(two, "experiments.trials=2", "experiments.first_trial=1",
                           "experiments.shard_trials=1")) == 0
    assert os.stat(tel).st_mtime_ns == mtime
    assert (_out(one) / "results.json").read_bytes() == (_out(two) / "results.json").read_bytes()
    # task=report merges the shards' telemetry into the same results as the one run's
    for root in (one, two):
        monkeypatch.chdir(root)
        assert servo_main(compose("servo", "task=report", "runs=t/servo/navigation",
                                  "out_dir=report", f"runs_dir={root}")) == 0
    for f in ("results.json", "table.md"):
        assert (one / "report" / f).read_bytes() == (two / "report" / f).read_bytes(), f


def test_report_reads_a_variant_with_an_underscore_whole():
    assert _split_trial("reference_potential_paper_A_00") == ("reference", "potential_paper", "A")
    assert _split_trial("oracle_paper_B_03") == ("oracle", "paper", "B")
    assert _split_trial("calibration") is None


def test_a_trial_stopped_by_a_signal_is_not_saved_for_resuming(tmp_path, monkeypatch):
    import servo.experiments.bench as bench

    (tmp_path / "telemetry").mkdir()

    def fake_trial(vcfg, task, path, s, q0, tel_path, detector):
        tel_path.write_text("t\n0\n")
        return {"outcome": "ABORT", "reason": "SIGTERM", "sim_time_s": 1.0, "wall_time_s": 0.1,
                "telemetry": tel_path.name}

    monkeypatch.setattr(bench, "run_trial", fake_trial)
    monkeypatch.setattr(bench, "_trial_start", lambda *a: ([0.0, 0.0, 0.0], None))
    monkeypatch.setattr(bench, "stop_requested", lambda: None)
    exp = {"first_trial": 0, "shard_trials": 3}
    rows = bench._run_path_trials({}, "navigation", "A", 5, 0, exp, tmp_path, None, "oracle",
                                  "paper", "d1")
    assert len(rows) == 3 and len(list((tmp_path / "rows").glob("oracle_*.json"))) == 3
    monkeypatch.setattr(bench, "stop_requested", lambda: "SIGTERM")
    exp = {"first_trial": 3, "shard_trials": 2}
    rows = bench._run_path_trials({}, "navigation", "A", 5, 0, exp, tmp_path, None, "oracle",
                                  "paper", "d1")
    assert len(rows) == 1                                          # stopped after the first
    assert not (tmp_path / "rows" / "oracle_paper_A_03.json").exists()
