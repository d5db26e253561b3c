"""Every config builder refuses a key it does not know, naming the key (one table, all packages)."""

from __future__ import annotations

import pytest
import yaml

from deploy.decision import DecisionRule
from deploy.plumbing.config import CONFIG_DIR
from servo.control.jacobian import CalibrationConfig
from servo.control.law import ControlConfig
from servo.loop.types import LoopConfig
from servo.rigs.simulated import build_sim_rig
from servo.world.appearance import Artefacts
from servo.world.contact import ContactParams
from servo.world.robot import RobotParams
from servo.world.trajectory import TrajectoryParams
from tests.helpers.config import compose


def _control(d):
    return ControlConfig.from_dict(d)


def _loop(d):
    return LoopConfig.from_dict(d)


def _calibration(d):
    return CalibrationConfig.from_dict(d)


def _decision(d):
    return DecisionRule.from_dict(d)


def _robot(d):
    return RobotParams.from_dict(d)


def _wall(d):
    return ContactParams.from_dict(d)


def _trajectory(d):
    return TrajectoryParams.from_dict(d)


def _artefacts(d):
    return Artefacts.from_dict(d)


def _sim_rig(d):
    robot = yaml.safe_load((CONFIG_DIR / "robot" / "default.yaml").read_text())
    cam = yaml.safe_load((CONFIG_DIR / "camera" / "default.yaml").read_text())
    cam.update(width=160, height=120)
    ideal = {"dt_phys_s": 0.02, "latency_s": 0.0, "pixel_noise_std": 0.0, "drop_prob": 0.0,
             "goal_mm": 130.0, "tracker_hz": 40.0, "tracker_noise_mm": 0.0}
    return build_sim_rig({"robot": robot, "camera": cam, **ideal, **d}, "A")


def _perturb(d):
    from omegaconf import OmegaConf

    from lumenseg.collection.collect import check_collect
    cfg = compose("collect", "detector=oracle", *[f"+collect.perturb.{k}={v}" for k, v in d.items()])
    return check_collect(OmegaConf.to_container(cfg, resolve=True))


def _augment(d):
    from lumenseg.data.augment import make_augmenter
    return make_augmenter(d)


# (builder, a mapping with one misspelt key, what the error says)
UNKNOWN_KEYS = [
    (_control, {"gian": 1.0}, "unknown keys"),
    (_loop, {"rate_hzz": 10.0}, r"loop config: unknown keys \['rate_hzz'\]"),
    (_calibration, {"stepp_rev": 0.1}, r"calibration config: unknown keys \['stepp_rev'\]"),
    (_decision, {"max_aera": 0.3}, "unknown key"),
    (_robot, {"bogus": 1}, "bogus"),
    (_wall, {"stifness": 1.0}, r"phantom.wall config: unknown keys \['stifness'\]"),
    (_trajectory, {"tilt": 1.0}, r"trajectory config: unknown keys \['tilt'\]"),
    (_artefacts, {"nois_std": 0.1}, r"artefacts config: unknown keys \['nois_std'\]"),
    (_sim_rig, {"latncy_s": 0.1}, "unknown keys"),
    (_perturb, {"noise": 1}, "collect.perturb: unknown keys"),
    (_augment, {"rotate": 5}, "unknown keys"),
]


@pytest.mark.parametrize(("build", "mapping", "fragment"), UNKNOWN_KEYS,
                         ids=[b.__name__.lstrip("_") for b, _, _ in UNKNOWN_KEYS])
def test_unknown_key_is_refused_by_name(build, mapping, fragment):
    with pytest.raises(ValueError, match=fragment):
        build(mapping)
