"""The real-rig code path on the HIL bench: registration, the two experiments, task=report, the
operator's view; plus the registration maths and the operator prompts without a bench."""

import json

import cv2
import numpy as np
import pytest

from servo.analysis.tables import write_table
from servo.experiments.bench import run_task
from servo.experiments.operator import ConsoleOperator, HilOperator, OperatorAbort
from servo.experiments.registration import (
    accepted,
    fit,
    load_mould,
    path_model,
    register,
    transform_error_rms,
)
from servo.loop.run import build_rig
from servo.loop.telemetry import read_telemetry
from servo.rigs.hil import random_rigid
from servo.tasks import servo_main
from tests.helpers.config import compose

# The bench in real time (time_scale=1). The emulated firmware replies at once with its latest
# encoders; the simulated robot (4-piece segment, a Newton contact solve per 20 ms physics step)
# runs on its own physics thread (servo/rigs/hil_firmware.py, SimFirmware), so a slow physics step makes
# the encoders older (phys_lag_s, the "hil bench: ... worst encoder lag" line at close), never a
# reply late (it was: calibration "motor link not back within 0.5 s", 2026-12-13). A physics
# thread behind the bench clock catches up in steps of up to rig.dt_phys_max_s (0.1 s). Faster
# than real time the physics could not keep up while the robot pressed the mould face (the
# calibration at the opening) on the loaded 2-core machine: time_scale=2 failed 1 of 1 runs
# there (encoders 0.6 s old, the calibration move never settled), time_scale=1 passed 3 of 3
# (2026-12-14). On a shared 2-core machine a thread can stall for half a second, so the
# bench-time watchdogs get more slack here (camera 5 s, firmware 1 s) and the camera runs at 15 fps
HIL = ["rig=hil", "rig.time_scale=1", "rig.camera.width=64", "rig.camera.height=48",
       "detector=oracle", "loop.stale_frame_s=5", "rig.motors.watchdog_ms=1000",
       "rig.camera_fps=15", "calibration.settle_s=0.2", "calibration.n_avg=3",
       "register.samples_per_corner=10", "rig.operator.trace_points=40"]


def cfg_with(tmp_path, *overrides):
    return compose("servo", f"runs_dir={tmp_path}", *overrides)


def test_fit_recovers_a_known_transform_and_limits_refuse(tmp_path):
    rng = np.random.default_rng(0)
    m = load_mould("B")
    R, t = random_rigid(3)                      # tracker-from-mould
    model = path_model("B", 130.0)
    corners = m["corners"] @ R.T + t + rng.normal(0, 0.2, (8, 3))
    trace = model[rng.choice(len(model), 60)] @ R.T + t + rng.normal(0, 0.3, (60, 3))
    f = fit(m["corners"], corners, trace, model)
    err = transform_error_rms(f["R"], f["t"], R, t, np.vstack([m["corners"], model]))
    assert err < 0.3 and f["corner_rms_mm"] < 0.6 and f["trace_n"] == 60
    swapped = corners[[1, 0, 2, 3, 4, 5, 6, 7]]        # two corners touched in the wrong order
    g = fit(m["corners"], swapped, trace, model)
    entry = {"corner_rms_mm": g["corner_rms_mm"], "trace": {"rms_mm": g["trace_rms_mm"]},
             "limits": {"max_corner_rms_mm": 1.0, "max_trace_rms_mm": 2.0}}
    ok, why = accepted(entry)
    assert not ok and "corner residual RMS" in why
    bad = tmp_path / "m.yaml"
    bad.write_text("corners_mm: [[0, 0, 0]]\n")
    with pytest.raises(ValueError, match="corners_mm must be 8 rows"):
        load_mould("A", str(bad))


def test_console_operator_prompts_and_quits():
    answers = iter(["", "q"])
    op = ConsoleOperator(input_fn=lambda _msg: next(answers), log=lambda _m: None)
    op.confirm("first")
    with pytest.raises(OperatorAbort, match="second"):
        op.confirm("second")


@pytest.mark.slow
def test_hil_register_recovers_the_hidden_transform(tmp_path):
    assert servo_main(cfg_with(tmp_path, *HIL, "task=register", "phantom_id=B")) == 0
    reg_file = tmp_path / "default" / "servo" / "register" / "registration.json"
    e = json.loads(reg_file.read_text())["paths"]["B"]
    assert e["hil_check"]["transform_error_rms_mm"] <= 0.5            # the criterion
    assert e["hil_check"]["tracker_noise_mm"] == pytest.approx(0.28)
    assert len(e["corners"]) == 8 and e["corner_rms_mm"] < 1.0 and e["trace"]["n"] == 40
    R = np.asarray(e["R"])
    assert np.allclose(R @ R.T, np.eye(3), atol=1e-9)
    # an impossible limit: refused, exit 1, registration.json keeps the accepted fit
    assert servo_main(cfg_with(tmp_path, *HIL, "task=register", "phantom_id=B",
                               "register.max_corner_rms_mm=0.01")) == 1
    assert (reg_file.parent / "registration.refused.json").is_file()
    assert json.loads(reg_file.read_text())["paths"]["B"]["corner_rms_mm"] == e["corner_rms_mm"]


def _report(tmp_path, folder, name):
    assert servo_main(cfg_with(tmp_path, "task=report", f"runs={folder}", f"name={name}")) == 0
    return tmp_path / name / "servo" / "report"


@pytest.mark.slow
def test_hil_navigation_end_to_end_and_report(tmp_path):
    # navigation without a registration is bad input, before anything moves
    assert servo_main(cfg_with(tmp_path, *HIL, "task=navigation", "experiments.paths=[A]")) == 2
    for p in ("A", "D"):
        assert servo_main(cfg_with(tmp_path, *HIL, "task=register", f"phantom_id={p}")) == 0
    assert servo_main(cfg_with(tmp_path, *HIL, "task=navigation", "experiments.trials=1",
                               "experiments.paths=[A,D]", "goal_plane_mm=8",
                               "controller.qdot_step=4")) == 0
    out = tmp_path / "default" / "servo" / "navigation"
    res = json.loads((out / "results.json").read_text())
    assert [g["path"] for g in res["groups"]] == ["A", "D"] and res["rig"] == "hil"
    for r in res["trials"]:
        assert r["success"] and r["mae"] < 2.5 and r["tracker_samples"] > 20, r
        # e_z from the tracker samples (40 Hz on a quiet machine; fewer when the polling thread
        # is starved on a loaded one), not from the 10 Hz control rows
        assert 12 < r["fs_hz"] < 50
        assert (out / "telemetry" / r["telemetry"].replace(".csv", ".tracker.csv")).is_file()
        cap = cv2.VideoCapture(str(out / r["video"]))
        assert cap.isOpened() and cap.read()[0]
    table = (out / "table.md").read_text()
    assert "HIL bench" in table and "MAE (mm)" in table and "81.2" in table
    assert (out / "paths.png").is_file() and (out / "registration.json").is_file()
    write_table(res, tmp_path / "again.md")                  # the table comes out of results.json
    assert (tmp_path / "again.md").read_text() == table
    rep = _report(tmp_path, out, "rep")
    assert (rep / "table.md").read_text() == table           # task=report reproduces it exactly
    assert (rep / "paths.png").is_file()


@pytest.mark.slow
def test_hil_centering_end_to_end_and_report(tmp_path):
    assert servo_main(cfg_with(tmp_path, *HIL, "task=centering", "experiments.trials=1",
                               "experiments.max_time_s=10")) == 0
    out = tmp_path / "default" / "servo" / "centering"
    res = json.loads((out / "results.json").read_text())
    r = res["trials"][0]
    assert r["rho0_px"] >= 200 * 64 / 640 * 0.8 and r["sse"] < 50 and r["rt"] > 0, r
    table = (out / "table.md").read_text()
    assert "Rise time (s)" in table and "HIL bench" in table and (out / "response.png").is_file()
    rep = _report(tmp_path, out, "rep")
    assert (rep / "table.md").read_text() == table


@pytest.mark.slow
def test_report_reproduces_a_sim_table(tmp_path):
    run_task(cfg_with(tmp_path, "rig.camera.width=64", "rig.camera.height=48", "detector=oracle",
                      "task=centering", "experiments.trials=2", "experiments.max_time_s=8"))
    out = tmp_path / "default" / "servo" / "centering"
    rep = _report(tmp_path, out, "rep")
    assert (rep / "table.md").read_text() == (out / "table.md").read_text()
    # a bare folder of telemetry (no results.json, no config.yaml) still gives the same metrics
    bare = tmp_path / "bare"
    bare.mkdir()
    for f in (out / "telemetry").glob("oracle_*.csv"):
        (bare / f.name).write_bytes(f.read_bytes())
    rep2 = _report(tmp_path, bare, "rep2")
    a = json.loads((rep2 / "results.json").read_text())["groups"][0]
    b = json.loads((out / "results.json").read_text())["groups"][0]
    assert a["sse"] == b["sse"] and a["rt"] == b["rt"] and a["n"] == 2


@pytest.mark.slow
def test_hil_task_run_goes_through_the_serial_emulator(tmp_path):
    code = servo_main(cfg_with(tmp_path, *HIL, "J=[[-240,0],[0,-240]]", "loop.max_time_s=3",
                               "loop.on_timeout=done", "rig.q0=[0.03,0.0,0.0]"))
    assert code == 0
    out = tmp_path / "default" / "servo" / "run"
    s = json.loads((out / "summary.json").read_text())
    tel = read_telemetry(out / "telemetry.csv")
    assert s["rig"] == "hil" and s["outcome"] == "DONE" and len(tel["t"]) >= 20
    assert {"flags", "e_mm", "contact", "tip_x", "phys_lag_s"} <= set(tel)   # flags, ground truth
    assert s["hil_physics"]["steps"] > 0 and s["hil_physics"]["error"] is None
    rx = np.asarray(tel["rx"], float)
    rx = rx[np.isfinite(rx)]
    assert abs(rx[-1]) < 0.5 * abs(rx[0])                         # it centred through the pty


@pytest.mark.slow
def test_operator_quit_stops_the_session_and_keeps_the_trials_done(tmp_path, monkeypatch):
    def confirm(self, msg):
        if msg.startswith("Trial") and "(2/2)" in msg:
            raise OperatorAbort(f"operator quit at: {msg}")

    monkeypatch.setattr(HilOperator, "confirm", confirm)
    assert servo_main(cfg_with(tmp_path, *HIL, "task=centering", "experiments.trials=2",
                               "experiments.max_time_s=4", "view.video=false")) == 1
    res = json.loads((tmp_path / "default" / "servo" / "centering" / "results.json").read_text())
    assert len(res["trials"]) == 1 and "OperatorAbort" in res["stopped"]
    assert res["trials"][0]["video"] is None


@pytest.mark.slow
def test_register_with_a_console_style_operator_records_the_trace(tmp_path):
    """The hardware branch: corners on Enter, then the trace recorded for register.trace_s while
    the (here simulated) hand moves the pointer along the lumen."""
    import threading
    import time

    from omegaconf import OmegaConf

    plain = OmegaConf.to_container(cfg_with(tmp_path, *HIL, "phantom_id=C", "register.trace_s=2"),
                                   resolve=True)
    rig = build_rig(plain, "C")
    dev = rig.bench["tracker_device"]
    model = path_model("C", 130.0)
    prompts = []

    class Hand(ConsoleOperator):
        def touch(self, label, point_model_mm):
            dev.pointer_world = np.asarray(point_model_mm, float)
            super().touch(label, point_model_mm)

        def confirm(self, msg):
            prompts.append(msg)
            if msg.startswith("Trace the lumen"):
                def sweep():
                    t0 = rig.clock.now()
                    while (u := (rig.clock.now() - t0) / 2.2) < 1.0:
                        dev.pointer_world = model[int(u * (len(model) - 1))]
                        time.sleep(0.002)
                threading.Thread(target=sweep, daemon=True).start()

    try:
        e = register(plain, rig, Hand(log=lambda _m: None), log=lambda _m: None)
    finally:
        rig.close()
    assert len(prompts) == 1 + 8 + 1 and e["trace"]["n"] >= 40
    assert e["hil_check"]["transform_error_rms_mm"] < 0.5 and accepted(e)[0]


@pytest.mark.slow
def test_report_reproduces_a_sim_navigation_table(tmp_path):
    """run_trial and task=report share one recipe (servo.analysis.trial_metrics.trial_metrics of the
    telemetry and <trial>_track.csv): the report gives the same table and the same trial rows."""
    run_task(cfg_with(tmp_path, "rig.camera.width=64", "rig.camera.height=48", "detector=oracle",
                      "task=navigation", "experiments.trials=1", "experiments.paths=[A]",
                      "rig.goal_mm=15", "controller.qdot_step=5"))
    out = tmp_path / "default" / "servo" / "navigation"
    rep = _report(tmp_path, out, "rep")
    assert (rep / "table.md").read_text() == (out / "table.md").read_text()
    assert (rep / "paths.png").is_file()
    a = json.loads((out / "results.json").read_text())["trials"][0]
    b = json.loads((rep / "results.json").read_text())["trials"][0]
    assert {k: b[k] for k in a if k in b} == {k: a[k] for k in a if k in b}
    assert {"mae", "ldlj", "contacts", "max_force_n", "stall_steps", "worst_bound_mm"} <= set(b)
