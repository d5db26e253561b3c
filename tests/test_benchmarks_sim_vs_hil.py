"""benchmarks/sim_vs_hil.py: the comparison against the goal's tolerances, both rigs' records
through the one pipeline, the HIL's world frame, and its commands; bad input exit 2."""

import numpy as np

from benchmarks.sim_vs_hil import (
    TOLERANCES,
    compare,
    hil_true_frame,
    main,
    record_metrics,
    trial_commands,
)
from servo.rigs.hil import random_rigid

BASE = {"mae": 0.40, "ldlj": -18.5, "ldlj_paper": -10.1, "sparc": -2.42, "maxae": 1.7, "ct": 67.6}


def test_compare_passes_within_and_fails_beyond_each_tolerance():
    ok = compare(BASE, {**BASE, "mae": 0.49, "ldlj": -18.21, "sparc": -2.71, "ldlj_paper": -10.39})
    assert ok["all_ok"] and all(ok[k]["ok"] for k in TOLERANCES)
    assert abs(ok["ldlj"]["diff"] - 0.29) < 1e-9 and ok["maxae"]["ok"] is None   # no tolerance
    for k, tol in TOLERANCES.items():
        for sign in (1, -1):
            bad = compare(BASE, {**BASE, k: BASE[k] + sign * 1.05 * tol})
            assert not bad["all_ok"] and bad[k]["ok"] is False
            assert all(bad[j]["ok"] for j in TOLERANCES if j != k)
    missing = compare(BASE, {**BASE, "sparc": float("nan")})
    assert missing["sparc"]["ok"] is False and missing["sparc"]["diff"] is None
    assert not missing["all_ok"]


def _record(t, p, noise=0.0, seed=0):
    m = p + noise * np.random.default_rng(seed).standard_normal(p.shape)
    return {"t": t, "x_trk": m[:, 0], "y_trk": m[:, 1], "z_trk": m[:, 2],
            "x": m[:, 0], "y": m[:, 1], "z": m[:, 2]}


def test_one_record_two_rigs_same_metrics_and_the_world_frame_undoes_the_hidden_transform():
    t = np.arange(0.0, 20.0, 0.025)
    z = 40.0 * (t / 20.0) ** 2 * (3 - 2 * t / 20.0)
    p = np.stack([0.3 * np.sin(t), 0.2 * np.cos(t / 3), z], axis=1)
    a = record_metrics(_record(t, p), 20.0, "A", 2.0)
    b = record_metrics(_record(t, p + [0.02, 0.0, 0.0]), 20.0, "A", 2.0)
    c = compare(a, b)
    assert c["all_ok"] and abs(c["mae"]["diff"]) < 0.03 and abs(c["ldlj"]["diff"]) < 1e-6
    noisy = compare(a, record_metrics(_record(t, p, noise=0.28), 20.0, "A", 2.0))
    assert not noisy["all_ok"]           # independent 0.28 mm noise moves LDJ beyond 0.3
    R, tr = random_rigid(7, 300.0)
    hil = _record(t, p @ R.T + tr)       # the tracker frame; x, y, z are not the world's
    w = hil_true_frame(hil, 7, 300.0)
    assert np.allclose(np.stack([w["x"], w["y"], w["z"]], axis=1), p)


def test_commands_and_bad_input(tmp_path, capsys):
    cmds = trial_commands("B", ["potential_paper"], 0.0, str(tmp_path), "n0")
    sim, (reg, hil) = cmds["sim"][0], cmds["hil"]
    assert "rig=sim" in sim and "rig.tracker_noise_mm=0" in sim and "name=n0_sim_B" in sim
    assert "task=register" in reg and "phantom_id=B" in reg and "rig.tracker.noise_mm=0" in reg
    assert "experiments.paths=[B]" in hil and "name=n0_hil_B" in hil and "detector=oracle" in hil
    assert sim[:2] == ["nice", "-n"] and int(hil[2]) - int(sim[2]) == -20   # -10 vs +10
    out = tmp_path / "o.json"
    for bad in (["--paths", "E"], ["--variants", "nope"], ["--noise-mm", "-1"],
                ["--out", str(tmp_path / "o.txt")]):
        assert main([*bad, "--out", str(out)] if "--out" not in bad else bad) == 2
        assert "sim_vs_hil: --" in capsys.readouterr().err
    assert not out.exists() and not (tmp_path / "o.txt").exists()
