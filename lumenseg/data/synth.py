"""The synthetic dataset (``lumenseg-synth``, lumenseg/data/synth_task.py): rendered from the
simulated world (servo.world).

    lumenseg-synth out=data/synth cases=12 frames=60 seed=0

Each case is one camera trajectory through one phantom (servo.world.trajectory), starting in front
of the opening or inside, kept where the robot can be by the bench's contact model (the same
servo.world.contact as the simulated rig; robot mode runs the simulated robot itself): training cases
cycle over the ten training hues on the paper's paths A-D or on random smooth paths; the last
``test_cases`` cases show the held-out hue and are listed under ``"test_cases"`` in dataset.json,
so the splits hold them out. Frames are stored at the camera size. Same seed, same bytes.
"""

from __future__ import annotations

import time
from collections.abc import Iterator, Mapping
from pathlib import Path

import numpy as np
from omegaconf import DictConfig

from deploy.plumbing.config import check_keys, plain_config
from lumenseg.data.align import align, read_rgb, real_frames
from lumenseg.data.format import write_case, write_dataset_json
from servo.world.appearance import HELD_OUT_HUE, TRAIN_HUES
from servo.world.contact import ContactParams
from servo.world.endoscope import EndoscopeLook, draw_look, look_appearance
from servo.world.phantom import Phantom, paper_phantom, random_phantom
from servo.world.realism import Realism, apply_realism, border_mask
from servo.world.render import Renderer, RenderResult
from servo.world.robot import Robot, RobotParams
from servo.world.trajectory import TrajectoryParams, camera_trajectory, robot_views
from servo.world.wall_turn import WallCases, wall_turn_poses
from servo.world.world import SimWorld

CAMERA_KEYS = ("width", "height", "fov_deg", "mask_depth_mm", "far_mm", "march_mm",
               "vignetting", "gamma", "artefacts", "border", "border_radius")


MIN_TRAIN_CASES = 3  # the case-grouped splits' 3 folds (configs/data/default.yaml data.split.n_folds)


def _mf_window() -> int:
    """The MF model's frame window (configs/data/default.yaml ``n_frames``, its one home)."""
    from omegaconf import OmegaConf

    from deploy.plumbing.config import CONFIG_DIR

    return int(OmegaConf.load(CONFIG_DIR / "data" / "default.yaml")["n_frames"])


def _integer(c: Mapping, key: str) -> int:
    v = c.get(key)
    if isinstance(v, bool) or not isinstance(v, int | float) or not float(v).is_integer():
        raise ValueError(f"{key}={v!r}: expected an integer")
    return int(v)


def check_synth_config(cfg: DictConfig | Mapping) -> None:
    """Refuse a ``lumenseg-synth`` config whose dataset the training could not use (ValueError
    naming the key): fewer than MIN_TRAIN_CASES training cases (cases - test_cases), or fewer
    frames per case than the MF window. ``lumenseg-synth`` runs it before anything is written;
    :func:`synthesize` itself also makes smaller sets (the tests' tiny datasets)."""
    c = plain_config(cfg)
    if c.get("montage_only"):
        return
    cases, n_test, frames = _integer(c, "cases"), _integer(c, "test_cases"), _integer(c, "frames")
    if n_test < 0:
        raise ValueError(f"test_cases={n_test}: expected 0 or more held-out cases")
    if cases - n_test < MIN_TRAIN_CASES:
        raise ValueError(f"cases={cases}: expected at least {n_test + MIN_TRAIN_CASES} "
                         f"(test_cases={n_test} held out + {MIN_TRAIN_CASES} training cases, "
                         f"the fewest the {MIN_TRAIN_CASES} case-grouped folds take)")
    window = _mf_window()
    if frames < window:
        raise ValueError(f"frames={frames}: expected at least {window} per case (the MF "
                         f"model's {window}-frame window)")
    fps = c.get("fps")
    if isinstance(fps, bool) or not isinstance(fps, int | float) or not fps > 0:
        raise ValueError(f"fps={fps!r}: expected a number > 0 (frames per second)")


def case_plan(cases: int, test_cases: int, seed: int, phantom_cfg: Mapping,
              prefix: str = "synth") -> list[dict]:
    """What each case shows: id (``<prefix>_<i>``), seed, path ('A'-'D' or 'random'), hue,
    held-out flag."""
    if cases < 1:
        raise ValueError(f"cases must be >= 1, got {cases}")
    if not 0 <= test_cases <= cases:
        raise ValueError(f"test_cases must be in [0, cases={cases}], got {test_cases}")
    frac = float(phantom_cfg["paper_fraction"])
    test_paths = list(phantom_cfg["test_paths"])
    if not test_paths:
        raise ValueError("phantom.test_paths must list at least one path")
    rng = np.random.default_rng([seed, 101])
    n_train = cases - test_cases
    plan = []
    for i in range(cases):
        cseed = seed * 1000 + i
        if i < n_train:
            hue = TRAIN_HUES[(i + seed) % len(TRAIN_HUES)]
            path = "ABCD"[i % 4] if rng.uniform() < frac else "random"
            held = False
        else:
            hue, path, held = HELD_OUT_HUE, str(test_paths[(i - n_train) % len(test_paths)]), True
        plan.append({"case_id": f"{prefix}_{i:03d}", "seed": cseed, "path": path, "hue": hue,
                     "held_out_hue": held})
    return plan


def make_phantom(entry: Mapping, phantom_cfg: Mapping, look: EndoscopeLook | None = None
                 ) -> Phantom:
    """The phantom of one case_plan entry (with a look: its mucosa instead of the entry's hue)."""
    art = dict(phantom_cfg.get("artefacts") or {})
    app = {"hue": entry["hue"]} if look is None else look_appearance(look)
    if entry["path"] == "random":
        return random_phantom(entry["seed"], artefacts=art,
                              max_curvature=float(phantom_cfg["max_curvature"]), **app)
    return paper_phantom(entry["path"], seed=entry["seed"], artefacts=art, **app)


def make_renderer(phantom: Phantom, camera_cfg: Mapping, look: EndoscopeLook | None = None
                  ) -> Renderer:
    check_keys(camera_cfg, CAMERA_KEYS, "camera")
    return Renderer(phantom, look=look, **dict(camera_cfg))


def look_camera(look: EndoscopeLook) -> dict:
    """Camera overrides of a case with the endoscope look (its FOV, label depth and border)."""
    return {"fov_deg": round(look.fov_deg, 3), "mask_depth_mm": round(look.mask_depth_mm, 3),
            "border": look.border, "border_radius": round(look.border_radius, 4),
            "artefacts": False}


def case_endoscope(entry: Mapping, endo_cfg: Mapping | None) -> EndoscopeLook | None:
    """The endoscope look of a training case (``endoscope.share`` of them, seeded), or None;
    held-out-hue test cases stay plain."""
    e = dict(endo_cfg or {})
    share = float(e.get("share", 0.0))
    if share <= 0 or entry["held_out_hue"]:
        return None
    rng = np.random.default_rng([int(entry["seed"]), 59])
    return draw_look(dict(e["look"]), int(entry["seed"])) if rng.uniform() < share else None


def case_wall(entry: Mapping, look: EndoscopeLook | None, wall: WallCases) -> dict | None:
    """The wall-turn arguments of a look case (``wall.share`` of the look cases, seeded: the
    scope turns into the wall close up and stays, so most frames show no lumen), or None."""
    if look is None or wall.share <= 0:
        return None
    if np.random.default_rng([int(entry["seed"]), 67]).uniform() >= wall.share:
        return None
    return wall.turn_args()


def align_plan(entry: Mapping, look: EndoscopeLook | None, align_cfg: Mapping | None,
               frames: list[str]) -> tuple[str, str | None, float]:
    """(method, real frame, beta) of one case: ``align.share`` of the look cases are aligned to
    one real frame drawn per case (a consistent video); ('none', None, 0) otherwise."""
    a = dict(align_cfg or {})
    method = str(a.get("method", "none"))
    if look is None or method == "none" or not frames:
        return "none", None, 0.0
    rng = np.random.default_rng([int(entry["seed"]), 61])
    if rng.uniform() >= float(a.get("share", 1.0)):
        return "none", None, 0.0
    lo, hi = a.get("beta", [0.01, 0.01])
    return method, frames[int(rng.integers(len(frames)))], float(rng.uniform(lo, hi))


def render_case(entry: Mapping, frames: int, camera_cfg: Mapping, phantom_cfg: Mapping,
                traj: TrajectoryParams, mode: str = "free", robot_cfg: Mapping | None = None,
                fps: float = 10.0, look: EndoscopeLook | None = None,
                turn: Mapping | None = None) -> Iterator[RenderResult]:
    """Render the frames of one case: a free camera trajectory (mode 'free'), the views of
    the simulated robot steered by a noisy centring loop (mode 'robot'), or (the
    parameters of :func:`case_wall`) as ``turn``, a turn into the wall close up; ``look``: the
    video-endoscope look (servo/world/endoscope.py) instead of the plain shading."""
    ph = make_phantom(entry, phantom_cfg, look)
    rd = make_renderer(ph, camera_cfg, look)
    rng = np.random.default_rng([entry["seed"], 17])
    rp = RobotParams.from_dict(dict(robot_cfg or {}))
    wall = ContactParams.from_dict(dict(phantom_cfg.get("wall") or {}))
    if turn is not None:
        poses, _ = wall_turn_poses(ph, frames, rng, **turn)
        for t, (p, r) in enumerate(poses):
            yield rd.render(p, r, seed=entry["seed"], t=t)
        return
    if mode == "robot":
        world = SimWorld(ph, Robot(rp, entry["seed"]), rd, seed=entry["seed"], contact=wall)
        yield from robot_views(world, frames, 1.0 / fps, rng)
        return
    if mode != "free":
        raise ValueError(f"trajectory mode must be 'free' or 'robot', got {mode!r}")
    poses = camera_trajectory(ph, frames, rng, traj, rp.robot_radius_mm, wall.max_indent_mm)
    for t, (p, r) in enumerate(poses):
        yield rd.render(p, r, seed=entry["seed"], t=t)


def case_look(entry: Mapping, border_cfg: Mapping | None, realism_cfg: Mapping | None
              ) -> tuple[dict, Realism | None]:
    """Per case (seeded): camera overrides for a black FOV border (``border.share`` of the
    cases) and the realism effects (``realism.share`` of the cases), or None."""
    rng = np.random.default_rng([int(entry["seed"]), 29])
    b, r = dict(border_cfg or {}), dict(realism_cfg or {})
    cam: dict = {}
    if rng.uniform() < float(b.get("share", 0.0)):  # no border config: no border
        kinds = list(b["kinds"])
        lo, hi = b["radius"]
        cam = {"border": str(kinds[int(rng.integers(len(kinds)))]),
               "border_radius": round(float(rng.uniform(lo, hi)), 4)}
    real = Realism.from_dict(dict(r.get("params") or {})) \
        if rng.uniform() < float(r.get("share", 0.0)) else None
    return cam, real


def synthesize(cfg: DictConfig | Mapping) -> dict:
    """Write the dataset described by ``cfg`` (see configs/synth.yaml); returns a summary."""
    c = plain_config(cfg)
    t0 = time.perf_counter()
    out = Path(c["out"])
    cases, frames, n_test = int(c["cases"]), int(c["frames"]), int(c["test_cases"])
    if frames < 1:
        raise ValueError(f"frames must be >= 1, got {frames}")
    fps = float(c["fps"])
    cam, phc = dict(c.get("camera") or {}), dict(c.get("phantom") or {})
    tcfg = dict(c.get("trajectory") or {})
    mode = str(tcfg.pop("mode", "free"))
    traj = TrajectoryParams.from_dict(tcfg)
    walls = WallCases.from_dict(c.get("wall_cases"))
    plan = case_plan(cases, n_test, int(c["seed"]), phc, str(c.get("prefix", "synth")))
    acfg = dict(c.get("align") or {})
    real_paths = real_frames(acfg["frames"]) if str(acfg.get("method", "none")) != "none" else []
    used_real: set[str] = set()
    ids, test_ids, areas = [], [], []
    for e in plan:
        endo = case_endoscope(e, c.get("endoscope"))
        if endo is None:
            look, real = case_look(e, c.get("border"), c.get("realism"))
        else:  # the look has its own border and effects
            look, real = look_camera(endo), None
        cam_e = {**cam, **look}
        wall = case_wall(e, endo, walls)
        results = list(render_case(e, frames, cam_e, phc, traj, mode, c.get("robot"), fps,
                                   endo, wall))
        if real is not None:  # one draw per case (seed fixed over its frames): a consistent video
            for r in results:
                r.image_rgb, r.mask = apply_realism(r.image_rgb, r.mask, np.random.default_rng(
                    [e["seed"], 31]), real)
        method, ref_path, beta = align_plan(e, endo, acfg, real_paths)
        if ref_path is not None:
            ref = read_rgb(ref_path)
            used_real.add(ref_path)
            h_w = results[0].image_rgb.shape[:2]
            keep = None if endo.border == "none" else \
                border_mask(h_w, endo.border, endo.border_radius)
            for r in results:
                r.image_rgb = align(r.image_rgb, ref, method, beta, keep)
        areas.extend(float(r.mask.mean()) for r in results)
        meta = {"source": "synthetic", "subject": e["path"] if e["path"] != "random"
                else f"R{e['seed']}", "hue": e["hue"], "fps": fps, "seed": e["seed"],
                "path": e["path"], "held_out_hue": e["held_out_hue"],
                "trajectory": mode if wall is None else "wall",
                "camera": {k: cam_e[k] for k in sorted(cam_e)},
                "realism": None if real is None else real.as_dict(),
                "endoscope": None if endo is None else endo.as_dict(),
                "align": None if ref_path is None else {"method": method, "frame": ref_path,
                                                         "beta": beta}}
        write_case(out, e["case_id"], (np.ascontiguousarray(r.image_rgb[..., ::-1]) for r in results),
                   (r.mask for r in results), meta)
        ids.append(e["case_id"])
        if e["held_out_hue"]:
            test_ids.append(e["case_id"])
    write_dataset_json(out, str(c["name"]), ids, source="synthetic",
                       test_cases=test_ids, held_out_hue=HELD_OUT_HUE,
                       train_hues=list(TRAIN_HUES), seed=int(c["seed"]),
                       **({"align": {"method": acfg["method"], "frames": sorted(used_real)}}
                          if used_real else {}))
    a = np.asarray(areas)
    return {"out": str(out), "cases": ids, "test_cases": test_ids, "frames": int(a.size),
            "lumen_area_mean": float(a.mean()), "empty_masks": int((a == 0).sum()),
            "seconds": time.perf_counter() - t0}
