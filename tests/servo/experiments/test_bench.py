"""The physical bench (issue 11): contact telemetry and bound, the paper's start poses, metrics at
the tracker's rate, SPARC below Nyquist, undefined step-response values, both potential wells."""

import json

import numpy as np
import pytest
from omegaconf import OmegaConf

from servo.analysis.metrics import peak_count, sparc, sparc_cutoff, step_response
from servo.control.law import (
    ControlConfig,
    Controller,
    huber_potential,
    paper_potential,
    paper_potential_gradient,
    potential_well_velocity,
)
from servo.experiments.bench import centering_start, navigation_start, run_task
from servo.experiments.shards import merge_results
from servo.loop.telemetry import read_telemetry
from servo.rigs.simulated import build_sim_rig
from servo.tasks import servo_main
from tests.helpers.config import compose

SMALL = ["rig.camera.width=80", "rig.camera.height=60", "detector=oracle", "experiments.workers=1"]


def cfg_with(tmp_path, *overrides):
    return compose("servo", f"runs_dir={tmp_path}", "name=b", *SMALL, *overrides)


def plain(tmp_path, *overrides):
    return OmegaConf.to_container(cfg_with(tmp_path, *overrides), resolve=True)


def test_centering_starts_as_in_the_paper(tmp_path):
    """Tip at the opening (in front of the face), segment in free space, detected centre >= 320 px
    at 640 px width (40 px at 80): impossible from inside the tube (about 171 px reachable)."""
    p = plain(tmp_path)
    exp = p["experiments"]
    assert exp["start_offset_px"] == 320
    for seed in (0, 1):
        q0, rho = centering_start(p, seed, exp)
        assert rho >= 320 * 80 / 640
        rig = build_sim_rig(p["rig"], "A", seed=seed, q0=q0)
        rig.read_frame()
        assert np.mean(rig.ground_truth_mask() > 0) >= exp["start_min_area"] == 0.01  # in view
        z = rig.world.progress_mm
        assert -20.5 <= z < 0.0 and not rig.world.in_contact
        assert rig.world.robot.base_position()[2] < 0          # the segment is outside
    with pytest.raises(ValueError, match="no start pose"):
        centering_start(p, 0, dict(exp, start_offset_px=2000, start_tries=3))


def test_navigation_starts_at_the_opening(tmp_path):
    p = plain(tmp_path)
    for seed in range(2):
        rig = build_sim_rig(p["rig"], "B", seed=seed, q0=navigation_start(p, seed, p["experiments"]))
        assert rig.world.progress_mm == pytest.approx(0.0, abs=1e-6)
        assert rig.world.tip_error_mm() < 2.5 and not rig.world.in_contact


@pytest.mark.slow
def test_path_d_with_the_oracle_keeps_the_wall_bound_on_every_row(tmp_path):
    res = run_task(cfg_with(tmp_path, "task=navigation", "experiments.trials=1",
                            "experiments.paths=[D]", "rig.goal_mm=40", "controller.qdot_step=5",
                            "experiments.max_time_s=60"))
    out = tmp_path / "b" / "servo" / "navigation"
    row = res["trials"][0]
    assert row["fs_hz"] == pytest.approx(40.0) and res["wall_bound"]["ok"] and row["worst_bound_mm"] <= 0.05
    tel = read_telemetry(out / "telemetry" / row["telemetry"])
    assert "indent_mm" in tel and "contact_force_n" in tel
    e, z = np.asarray(tel["e_mm"]), np.asarray(tel["tip_z"])
    ind = np.asarray(tel["indent_mm"])
    inside = np.isfinite(e) & (z >= 0)
    assert np.all(e[inside] <= 7.5 - 5.0 + ind[inside] + 0.05)
    track = (out / "telemetry" / row["track"]).read_text().splitlines()
    t = np.array([float(r.split(",")[0]) for r in track[1:]])
    assert np.allclose(np.diff(t), 1 / 40.0, atol=1e-6)       # the tracker's rate, not 10 Hz
    assert {"np_per_m", "np_count", "ldlj_paper", "max_indent_mm", "max_force_n"} <= set(row)
    assert json.loads((out / "results.json").read_text())["wall_bound"]["ok"]


def test_contact_parameter_out_of_range_is_exit_2(tmp_path, capsys):
    assert servo_main(cfg_with(tmp_path, "rig.phantom.wall.stiffness_n_mm=-1")) == 2
    assert "stiffness_n_mm" in capsys.readouterr().err
    assert servo_main(cfg_with(tmp_path, "rig.phantom.wall.max_indent_mm=8")) == 2
    assert not (tmp_path / "b").exists()                     # refused before anything ran


def test_sparc_does_not_depend_on_the_sampling_rate():
    """A smooth movement at 10 Hz and at 100 Hz: SPARC within 0.1 (the band stops at fs/2)."""
    for dur in (2.0, 6.0):
        vals = []
        for fs in (10.0, 100.0):
            t = np.arange(0.0, dur, 1.0 / fs)
            vals.append(sparc(np.exp(-0.5 * ((t - dur / 2) / (dur / 8)) ** 2), fs))
        assert abs(vals[0] - vals[1]) < 0.1, vals
    assert sparc_cutoff(10.0) == 5.0 and sparc_cutoff(40.0) == 10.0


def test_undefined_step_response_values_are_nan():
    t = np.linspace(0, 10, 101)
    zero = np.zeros_like(t)
    m = step_response(t, zero, zero, zero)                   # degenerate start rho(t0) = 0
    assert all(np.isnan(m[k]) for k in ("sse", "rt", "st", "os_x", "os_y"))
    px = 2.0 * np.exp(-t) - 0.3 * (1 - np.exp(-t))           # x starts 2 px off, ends past centre
    py = 100.0 * np.exp(-t)
    m = step_response(t, px, py, np.hypot(px, py))
    assert np.isnan(m["os_x"])                               # not (0.3/2 + ...) = 490 %
    assert m["os_x_rho"] == pytest.approx(0.3 * (1 - np.exp(-10)) / 100.0 * 100, rel=1e-3)
    stuck = step_response(t, 50.0 + 0 * t, 0 * t, 50.0 + 0 * t)  # never crosses 0.2
    assert np.isnan(stuck["rt"]) and np.isnan(stuck["st"])


def test_peak_count_is_the_raw_count():
    t = np.arange(0, 4, 0.025)
    v = 1.0 + np.sin(2 * np.pi * t)                          # peaks at 0.25, 1.25, 2.25, 3.25 s
    assert peak_count(v) == 4


def test_huber_potential_hand_values():
    d = 10.0
    assert huber_potential(np.array([3.0, 4.0]), d) == pytest.approx(12.5)
    assert huber_potential(np.array([30.0, 40.0]), d) == pytest.approx(10 * 50 - 50)
    np.testing.assert_allclose(potential_well_velocity(np.array([3.0, 4.0]), d), [-3, -4])
    np.testing.assert_allclose(potential_well_velocity(np.array([30.0, 40.0]), d), [-6, -8])


def test_paper_potential_hand_values_and_integration():
    d = 10.0
    # inside: psi1 = rho/delta = 0.5, U = 1/2 * 0.5 * 25 = 6.25, grad = 1.5 rho/delta r
    assert paper_potential(np.array([3.0, 4.0]), d) == pytest.approx(6.25)
    np.testing.assert_allclose(paper_potential_gradient(np.array([3.0, 4.0]), d), [2.25, 3.0])
    # outside: psi2 = delta, kappa = -delta^2/2: U = 10 * 50 - 50, grad = delta r/rho
    assert paper_potential(np.array([30.0, 40.0]), d) == pytest.approx(450.0)
    np.testing.assert_allclose(paper_potential_gradient(np.array([30.0, 40.0]), d), [6.0, 8.0])
    # continuous U at the border, the gradient jumps from 1.5 delta to delta
    assert paper_potential(np.array([d - 1e-9, 0]), d) == pytest.approx(
        paper_potential(np.array([d, 0]), d), abs=1e-6)
    # grad U = m dv/dt, m = 1: v integrates (b = 0 is the literal equation)
    cfg = ControlConfig.from_dict({"potential": "paper", "paper_damping_per_s": 0.0,
                                   "delta_px": 25.0})
    c = Controller(cfg, np.eye(2) * 100, (640, 480), dt=0.1)
    r = np.array([3.0, 4.0])
    g = paper_potential_gradient(r, 25.0)
    np.testing.assert_allclose(c.feature_velocity(r), -0.1 * g)
    np.testing.assert_allclose(c.feature_velocity(r), -0.2 * g)
    damped = Controller(ControlConfig.from_dict({"potential": "paper", "paper_damping_per_s": 2.0}),
                        np.eye(2) * 100, (640, 480), dt=0.1)
    v1 = damped.feature_velocity(r)
    np.testing.assert_allclose(damped.feature_velocity(r), v1 + 0.1 * (-g - 2.0 * v1))
    with pytest.raises(ValueError, match="controller.potential"):
        ControlConfig.from_dict({"potential": "quadratic"})


def test_merge_results_resummarises_split_runs(tmp_path):
    import json as _json

    def part(k, sse):
        return {"task": "centering", "seed": 0, "groups": [], "image_size": [80, 60],
                "trials": [{"trial": f"t{k}", "detector": "oracle", "variant": "v", "path": "A",
                            "sse": sse, "rt": float("nan"), "worst_bound_mm": -1.0 - k}]}
    ins = []
    for k, sse in enumerate((1.0, 3.0)):
        p = tmp_path / f"r{k}.json"
        p.write_text(_json.dumps(part(k, sse)))
        ins.append(p)
    res = merge_results(ins, tmp_path / "m")
    g = res["groups"][0]
    assert g["n"] == 2 and g["sse"]["mean"] == 2.0 and g["rt"]["n"] == 0
    assert res["wall_bound"]["worst_mm"] == -1.0 and res["wall_bound"]["ok"]
    assert "n/a (2 of 2)" in (tmp_path / "m" / "table.md").read_text()


@pytest.mark.parametrize("override,key", [
    ("rig.robot.stage_kp=-1", "rig.robot.stage_kp"),
    ("rig.robot.stage_max_accel_mm_s2=0", "rig.robot.stage_max_accel_mm_s2"),
    ("rig.tracker_noise_mm=-0.1", "rig.tracker_noise_mm"),
    ("tracker_metrics.lowpass_hz=20", "tracker_metrics.lowpass_hz"),
    ("tracker_metrics.lowpass_hz=0", "tracker_metrics.lowpass_hz"),
])
def test_stage_tracker_and_filter_out_of_range_are_exit_2(tmp_path, capsys, override, key):
    assert servo_main(cfg_with(tmp_path, "task=navigation", override)) == 2
    err = capsys.readouterr().err
    assert key in err and len(err.strip().splitlines()) == 1
    assert not (tmp_path / "b").exists()                     # refused before the rig opened


def test_filter_cut_off_at_the_hil_trackers_nyquist_is_exit_2(tmp_path, capsys):
    assert servo_main(compose("servo", f"runs_dir={tmp_path}", "name=b", "rig=hil",
                              "detector=oracle", "task=navigation", "rig.tracker.rate_hz=4",
                              "tracker_metrics.lowpass_hz=2")) == 2
    err = capsys.readouterr().err
    assert "tracker_metrics.lowpass_hz" in err and "rig.tracker.rate_hz" in err
    assert servo_main(compose("servo", f"runs_dir={tmp_path}", "name=b", "rig=hil",
                              "detector=oracle", "task=navigation", "rig.tracker.noise_mm=-1")) == 2
    assert "rig.tracker.noise_mm" in capsys.readouterr().err
    assert not (tmp_path / "b").exists()
