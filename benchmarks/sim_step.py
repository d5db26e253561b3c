"""Cost of one physics step of the simulated world (robot + wall-contact solve), ms per step.

    OMP_NUM_THREADS=1 .venv/bin/python benchmarks/sim_step.py [--steps 300] [--repeats 3]
        [--baseline-tree /path/to/another/checkout] [--profile]

Path D, the robot from configs/robot/default.yaml, ``--steps`` steps of ``--dt`` s (0.02, the
HIL bench's ``dt_phys_s``), two scenarios: ``insert`` from q = 0 with qdot = [0.05, 0.02, 2.0]
(rev/s, rev/s, mm/s): it bends and inserts into the S curve and presses the wall; ``face``: the
tip at the opening, the motors bending it in turn against the mould face's rim (what the
calibration does; the contact solve's costliest case). The HIL
bench's emulated firmware runs this step on its physics thread (servo/rigs/hil.py), so it must
stay well under dt_phys_s / time_scale of wall time.

``--baseline-tree``: the same benchmark, in a subprocess with that tree first on the path,
alternated with this tree's runs (same machine, same load: compare the ratio), and the two
trajectories compared (joints, piece bends, tip pose, indentation, force; max abs difference).
Writes benchmarks/results/sim_step.json (or --out).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from deploy.plumbing.fileio import write_json_atomic
from servo.world.phantom import paper_phantom
from servo.world.render import Renderer
from servo.world.robot import Robot, RobotParams
from servo.world.world import SimWorld

ROOT = Path(__file__).resolve().parent.parent
RESULTS = ROOT / "benchmarks" / "results" / "sim_step.json"
QDOT = (0.05, 0.02, 2.0)


def make_world(path: str = "D"):
    import yaml

    rp = yaml.safe_load((ROOT / "configs" / "robot" / "default.yaml").read_text())
    phantom = paper_phantom(path, seed=0)
    return SimWorld(phantom, Robot(RobotParams.from_dict(rp), seed=0),
                    Renderer(phantom, width=32, height=24), seed=0)


def command(scenario: str, k: int) -> np.ndarray:
    """The velocity command of step k: ``insert`` QDOT throughout; ``face`` (the calibration's
    case: the tip at the opening, bending against the mould face's rim) the motors in turn,
    +-0.25 rev/s, 25 steps each."""
    if scenario == "insert":
        return np.asarray(QDOT)
    ph = (k // 25) % 4
    return np.array([0.25 * (1, 0, -1, 0)[ph], 0.25 * (0, 1, 0, -1)[ph], 0.0])


def trajectory(world, steps: int, dt: float, scenario: str = "insert"
               ) -> tuple[dict, float, float]:
    """Step ``world``; returns the per-step state arrays and the wall and CPU (process) time (s)
    of the steps."""
    rows: dict[str, list] = {k: [] for k in ("q", "bends", "tip_p", "tip_R", "indent", "force")}
    if scenario == "face":
        world.reset(np.array([-0.005, 0.009, 0.0]))
    spent = cpu = 0.0
    for k in range(steps):
        qdot = command(scenario, k)
        t0, c0 = time.perf_counter(), time.process_time()
        world.step(qdot, dt)
        spent += time.perf_counter() - t0
        cpu += time.process_time() - c0
        p, R = world.tip_pose()
        rows["q"].append(world.robot.q.copy())
        rows["bends"].append(world.robot.piece_bends())
        rows["tip_p"].append(p)
        rows["tip_R"].append(R)
        rows["indent"].append(world.indent_mm)
        rows["force"].append(world.contact_force_n)
    return {k: np.asarray(v) for k, v in rows.items()}, spent, cpu


def run_here(steps: int, dt: float, path: str, save: str | None, scenario: str = "insert"
             ) -> dict:
    world = make_world(path)
    traj, spent, cpu = trajectory(world, steps, dt, scenario)
    if save:
        np.savez(save, **traj)
    return {"ms_per_step": 1e3 * spent / steps, "cpu_ms_per_step": 1e3 * cpu / steps,
            "contact_steps": int(world.contact_steps),
            "stall_steps": int(world.stall_steps), "max_indent_mm": float(world.max_indent_mm)}


def run_tree(tree: str, steps: int, dt: float, path: str, save: str, scenario: str) -> dict:
    env = dict(os.environ, PYTHONPATH=tree, OMP_NUM_THREADS=os.environ.get("OMP_NUM_THREADS", "1"))
    code = (f"import sys, json; sys.path.insert(0, {str(ROOT / 'benchmarks')!r}); import sim_step; "
            f"print(json.dumps(sim_step.run_here({steps}, {dt}, {path!r}, {save!r}, "
            f"{scenario!r})))")
    out = subprocess.run([sys.executable, "-c", code], env=env, cwd=tree, check=True,
                         capture_output=True, text=True).stdout
    return json.loads(out.strip().splitlines()[-1])


def _fmt(r: dict) -> str:
    return f"{r['ms_per_step']:.2f} ms/step wall, {r['cpu_ms_per_step']:.2f} CPU"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--steps", type=int, default=300)
    ap.add_argument("--dt", type=float, default=0.02)
    ap.add_argument("--path", default="D")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--scenarios", default="insert,face", help="comma-separated: insert, face")
    ap.add_argument("--baseline-tree", default=None)
    ap.add_argument("--profile", action="store_true", help="cProfile one run (top 25, cumulative)")
    ap.add_argument("--sort", default="tottime", help="--profile: the pstats sort key")
    ap.add_argument("--out", default=str(RESULTS))
    a = ap.parse_args(argv)
    if a.profile:
        import cProfile
        import pstats

        world = make_world(a.path)
        prof = cProfile.Profile()
        prof.enable()
        trajectory(world, a.steps, a.dt, a.scenarios.split(",")[0])
        prof.disable()
        pstats.Stats(prof).sort_stats(a.sort).print_stats(25)
        return 0
    tmp = Path(tempfile.mkdtemp(prefix="sim_step_"))
    res: dict = {"machine": platform.processor() or platform.machine(), "cpus": os.cpu_count(),
                 "time": time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime()),
                 "command": "benchmarks/sim_step.py " + " ".join(sys.argv[1:] if argv is None
                                                                else argv),
                 "path": a.path, "steps": a.steps, "dt_s": a.dt, "scenarios": {}}
    for scen in a.scenarios.split(","):
        runs: dict[str, list] = {"this": [], "baseline": []}
        for k in range(a.repeats):         # alternated: the same load for both trees
            runs["this"].append(run_tree(str(ROOT), a.steps, a.dt, a.path,
                                         str(tmp / "this.npz"), scen))
            if a.baseline_tree:
                runs["baseline"].append(run_tree(a.baseline_tree, a.steps, a.dt, a.path,
                                                 str(tmp / "base.npz"), scen))
            print(f"{scen} {k + 1}/{a.repeats}: this " + _fmt(runs["this"][-1])
                  + (", baseline " + _fmt(runs["baseline"][-1]) if a.baseline_tree else ""))
        r = {"this": runs["this"],
             "this_ms_per_step_min": min(x["ms_per_step"] for x in runs["this"]),
             "this_cpu_ms_per_step_min": min(x["cpu_ms_per_step"] for x in runs["this"])}
        if a.baseline_tree:
            r["baseline"] = runs["baseline"]
            r["baseline_ms_per_step_min"] = min(x["ms_per_step"] for x in runs["baseline"])
            r["baseline_cpu_ms_per_step_min"] = min(x["cpu_ms_per_step"] for x in runs["baseline"])
            r["speedup_min_over_min"] = r["baseline_ms_per_step_min"] / r["this_ms_per_step_min"]
            r["cpu_speedup_min_over_min"] = (r["baseline_cpu_ms_per_step_min"]
                                             / r["this_cpu_ms_per_step_min"])
            x, y = np.load(tmp / "this.npz"), np.load(tmp / "base.npz")
            r["max_abs_diff"] = {k: float(np.max(np.abs(x[k] - y[k]))) for k in x.files}
            print(f"{scen}: speedup (min/min) wall {r['speedup_min_over_min']:.2f}x, CPU "
                  f"{r['cpu_speedup_min_over_min']:.2f}x; max |diff| "
                  + ", ".join(f"{k} {v:.2e}" for k, v in r["max_abs_diff"].items()))
        res["scenarios"][scen] = r
    if a.baseline_tree:
        res["baseline_tree"] = a.baseline_tree
    write_json_atomic(a.out, res, sort_keys=False)
    print(f"-> {a.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
