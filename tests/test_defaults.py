"""One source of truth for defaults: the YAML of configs/. Every dataclass (or constructor) that
mirrors a config group has, field by field, the default the composed config gives; a drift
(e.g. LoopConfig.max_time_s 300 while configs/servo.yaml says 400) fails here. Fields that no
YAML holds are listed with the reason, and so are the YAML keys that are not fields."""

from __future__ import annotations

import dataclasses
import inspect
from collections.abc import Mapping

import pytest
from omegaconf import OmegaConf

from servo.control.jacobian import CalibrationConfig
from servo.control.law import ControlConfig
from servo.loop.types import LoopConfig
from servo.world.appearance import Artefacts
from servo.world.contact import ContactParams
from servo.world.render import Renderer
from servo.world.robot import RobotParams
from servo.world.trajectory import TrajectoryParams
from servo.world.wall_turn import WallCases
from tests.helpers.config import compose


def _renderer_defaults() -> dict:
    sig = inspect.signature(Renderer.__init__)
    return {k: p.default for k, p in sig.parameters.items() if p.default is not p.empty}


def _dataclass_defaults(cls: type) -> dict:
    out = {}
    for f in dataclasses.fields(cls):
        if f.default is not dataclasses.MISSING:
            out[f.name] = f.default
        elif f.default_factory is not dataclasses.MISSING:
            out[f.name] = f.default_factory()
    return out


# (defaults in code, config, node of the composed config,
#  {field: why no YAML holds it, or why its default differs on purpose}, {YAML key: why it is not a field})
TABLE = {
    "LoopConfig": (LoopConfig, "servo", "loop",
                   {"calibrate_only": "set by the code of a calibration-only run",
                    "jacobian_update": "controller.jacobian_update (servo.control.law.split_controller)"},
                   {}),
    "ControlConfig": (ControlConfig, "servo", "controller",
                      {"extra": "not a setting"},
                      {"jacobian_update": "goes to LoopConfig (servo.control.law.split_controller)"}),
    "CalibrationConfig": (CalibrationConfig, "servo", "calibration", {}, {}),
    "RobotParams (rig)": (RobotParams, "servo", "rig.robot", {}, {}),
    "RobotParams (synth)": (RobotParams, "synth", "robot", {}, {}),
    "ContactParams (rig)": (ContactParams, "servo", "rig.phantom.wall", {}, {}),
    "ContactParams (synth)": (ContactParams, "synth", "phantom.wall", {}, {}),
    "TrajectoryParams": (TrajectoryParams, "synth", "trajectory", {},
                         {"mode": "chooses camera_trajectory or robot_views (lumenseg.data.synth)"}),
    "WallCases": (WallCases, "synth", "wall_cases", {}, {}),
    "Artefacts": (Artefacts, "synth", "phantom.artefacts",
                  {"bubbles": "0 on the simulated rig's phantom (which takes no artefacts "
                              "config); the synthetic dataset's 2 come from the YAML"},
                  {}),
    "Renderer (rig camera)": (Renderer, "servo", "rig.camera",
                              {"phantom": "not a setting",
                               "look": "drawn per case from configs/endoscope/ (lumenseg.data.synth)"},
                              {}),
    "Renderer (synth camera)": (Renderer, "synth", "camera",
                                {"phantom": "not a setting",
                                 "look": "drawn per case from configs/endoscope/ (lumenseg.data.synth)"},
                                {}),
}


def _plain(v):
    if isinstance(v, tuple | list):
        return [_plain(x) for x in v]
    if isinstance(v, Mapping):
        return {k: _plain(x) for k, x in v.items()}
    return v


@pytest.fixture(scope="module")
def configs():
    return {name: OmegaConf.to_container(compose(name), resolve=True)
            for name in ("servo", "synth")}


@pytest.mark.parametrize("row", sorted(TABLE))
def test_code_defaults_equal_the_yaml(row, configs):
    cls, config, node, code_only, yaml_only = TABLE[row]
    yaml = configs[config]
    for part in node.split("."):
        yaml = yaml[part]
    code = _renderer_defaults() if cls is Renderer else _dataclass_defaults(cls)
    missing = sorted(set(code) - set(yaml) - set(code_only))
    assert not missing, f"{row}: defaults only in code, not in {config}.yaml {node}: {missing}"
    unknown = sorted(set(yaml) - set(code) - set(yaml_only))
    assert not unknown, f"{row}: {config}.yaml {node} keys that are not fields: {unknown}"
    drift = {k: (code[k], yaml[k]) for k in sorted(set(code) & set(yaml) - set(code_only))
             if _plain(code[k]) != pytest.approx(_plain(yaml[k]))}
    assert not drift, f"{row}: code default != {config}.yaml {node} (code, yaml): {drift}"


def test_a_drift_is_caught(configs):
    """The check itself: the old LoopConfig.max_time_s = 300 against servo.yaml's 400."""
    assert configs["servo"]["loop"]["max_time_s"] == 400.0
    old = dataclasses.make_dataclass("OldLoop", [("max_time_s", float, 300.0)])
    assert _dataclass_defaults(old)["max_time_s"] != pytest.approx(
        configs["servo"]["loop"]["max_time_s"])
