"""Short centring and navigation experiments (oracle, few trials) write every output; seeded."""

import json

import pytest

from servo.experiments.bench import run_task, trials_per_path, variants, with_variant
from tests.helpers.config import compose

SMALL = ["rig.camera.width=160", "rig.camera.height=120", "detector=oracle",
         "experiments.workers=1"]  # short trials: spawning workers would cost more than it saves


def cfg_with(tmp_path, name, *overrides):
    return compose("servo", f"runs_dir={tmp_path}", f"name={name}", *SMALL, *overrides)


@pytest.mark.slow
def test_centering_outputs_and_determinism(tmp_path):
    ov = ["task=centering", "experiments.trials=1", "experiments.max_time_s=12"]
    r1 = run_task(cfg_with(tmp_path, "c1", *ov))
    out = tmp_path / "c1" / "servo" / "centering"
    for f in ("results.json", "table.md", "response.png", "config.yaml",
              "telemetry/oracle_paper_A_00.csv", "telemetry/calibration_A.csv"):
        assert (out / f).is_file(), f
    row = r1["trials"][0]
    assert row["rho0_px"] >= 200 * 160 / 640 and row["rt"] > 0 and row["sse"] < 20
    assert "Rise time (s)" in (out / "table.md").read_text()
    r2 = run_task(cfg_with(tmp_path, "c2", *ov))
    keys = ("sse", "rt", "st", "os_x", "os_y", "q0")
    assert [r2["trials"][0][k] for k in keys] == [row[k] for k in keys]
    assert json.loads((out / "results.json").read_text())["groups"][0]["n"] == 1


@pytest.mark.slow
def test_navigation_outputs_with_variants(tmp_path):
    run_task(cfg_with(tmp_path, "n", "task=navigation", "experiments.trials=1",
                      "experiments.paths=[A]", "experiments.variants=[paper,extended]",
                      "rig.goal_mm=30", "controller.qdot_step=5"))
    out = tmp_path / "n" / "servo" / "navigation"
    res = json.loads((out / "results.json").read_text())
    assert len(res["trials"]) == 2 and {g["variant"] for g in res["groups"]} == {"paper", "extended"}
    for r in res["trials"]:
        assert r["success"] and r["mae"] < 2.5 and (out / "telemetry" / r["telemetry"]).is_file()
    assert (out / "paths.png").is_file()
    table = (out / "table.md").read_text()
    assert "MAE (mm)" in table and "Comparison" in table and "81.2" in table


@pytest.mark.slow
def test_detector_comparison_with_named_models(tmp_path, dark_model_dir):
    res = run_task(cfg_with(tmp_path, "d", "task=centering", "experiments.trials=1",
                            "experiments.max_time_s=12", "experiments.detectors=[oracle,dark]",
                            f"+experiments.models.dark={dark_model_dir}"))
    assert [g["detector"] for g in res["groups"]] == ["oracle", "dark"]
    assert res["trials"][0]["q0"] == res["trials"][1]["q0"]      # same seeds for both
    oracle, dark = res["trials"]
    # the start is chosen on the ground truth (>= 80 px at 160); the toy grey-threshold model
    # sees its own dark centre there (it also takes the shaded mould face for lumen)
    assert oracle["rho0_px"] >= 80 and dark["rho0_px"] is not None, res["trials"]
    assert all(r["sse"] < 50 for r in res["trials"]), res["trials"]
    with pytest.raises(ValueError, match="experiments.detectors"):
        run_task(cfg_with(tmp_path, "e", "task=centering", "experiments.detectors=[sf]"))


def test_experiment_config_errors():
    assert trials_per_path("navigation", {}) == {"A": 5, "B": 15, "C": 15, "D": 15}
    assert trials_per_path("centering", {"trials": 3}) == {"A": 3}
    with pytest.raises(ValueError, match="unknown path"):
        trials_per_path("navigation", {"paths": ["E"]})
    with pytest.raises(ValueError, match="unknown variant"):
        with_variant({"controller": {}}, "magic")
    c = with_variant({"controller": {"jacobian_update": {"enabled": False, "alpha": 0.1}}}, "extended")
    assert c["controller"]["jacobian_update"] == {"enabled": True, "alpha": 0.1}
    assert set(variants()) >= {"paper", "online", "continuity", "anisotropic", "extended"}


@pytest.mark.parametrize("variant", variants())
def test_variant_is_the_config_option(variant):
    """experiments.variants=[v] on the paper's controller = the run's controller=v."""
    from omegaconf import OmegaConf

    def controller(*ov):
        return OmegaConf.to_container(compose("servo", *ov), resolve=True)

    assert with_variant(controller(), variant)["controller"] == \
        controller(f"controller={variant}")["controller"]


@pytest.mark.slow
def test_parallel_groups_give_the_same_rows(tmp_path):
    """experiments.workers=2 runs the (detector, path) groups in two spawned processes; the rows
    and telemetry are those of workers=1, in the same order."""
    ov = ["task=centering", "experiments.trials=1", "experiments.max_time_s=4",
          "experiments.detectors=[oracle,darkest]"]
    rows = {}
    for w in (1, 2):
        res = run_task(cfg_with(tmp_path, f"w{w}", *ov, f"experiments.workers={w}"))
        rows[w] = [{k: v for k, v in r.items() if "wall" not in k and "latency" not in k}
                   for r in res["trials"]]  # measured wall-clock times differ run to run
    assert [r["trial"] for r in rows[1]] == ["oracle_paper_A_00", "darkest_paper_A_00"]
    assert json.dumps(rows[2], default=float) == json.dumps(rows[1], default=float)  # NaN == NaN
    for w in (1, 2):
        assert (tmp_path / f"w{w}" / "servo/centering/telemetry/darkest_paper_A_00.csv").is_file()


def test_bad_workers_value_is_refused(tmp_path):
    for bad in ("0", "many", "true"):
        with pytest.raises(ValueError, match="experiments.workers"):
            run_task(cfg_with(tmp_path, "bad", "task=centering", f"experiments.workers={bad}"))
    assert not (tmp_path / "bad").exists()
