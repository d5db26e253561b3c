"""deploy/ must run on the rig computer without torch or lumenseg (numpy, opencv, onnxruntime)."""

import subprocess
import sys
import textwrap
from pathlib import Path

import cv2
import numpy as np

REPO = Path(__file__).resolve().parents[2]

BLOCKER = textwrap.dedent("""
    import sys
    BLOCKED = ("torch", "torchvision", "lumenseg", "onnx")
    class Block:
        def find_spec(self, name, path=None, target=None):
            if name.split(".")[0] in BLOCKED:
                raise ImportError(f"blocked import of {name} in deploy")
            return None
    sys.meta_path.insert(0, Block())
""")


def test_deploy_runs_without_torch_lumenseg_or_onnx(red_folder, disk_frame, tmp_path):
    video = tmp_path / "clip.mp4"
    w = cv2.VideoWriter(str(video), cv2.VideoWriter_fourcc(*"mp4v"), 10, (320, 240))
    for x in range(60, 260, 20):
        w.write(disk_frame(320, 240, x, 120, 30))
    w.release()
    out = tmp_path / "annotated.mp4"
    code = BLOCKER + textwrap.dedent(f"""
        import deploy, deploy.center, deploy.manifest, deploy.window, deploy.preprocess
        from deploy.__main__ import main
        det = deploy.LumenDetector({str(red_folder)!r})
        assert main([{str(red_folder)!r}, {str(video)!r}, "--out", {str(out)!r}]) == 0
        bad = [m for m in sys.modules if m.split(".")[0] in BLOCKED]
        assert not bad, bad
        print("OK")
    """)
    r = subprocess.run([sys.executable, "-c", code], cwd=REPO, capture_output=True, text=True,
                       timeout=120)
    assert r.returncode == 0, r.stderr
    assert "OK" in r.stdout and "10 frames" in r.stdout
    cap = cv2.VideoCapture(str(out))
    n = 0
    while cap.read()[0]:
        n += 1
    assert n == 10


def test_video_cli_errors(red_folder, tmp_path, capsys):
    from deploy.__main__ import main

    assert main([str(tmp_path / "nomodel"), "x.mp4"]) == 2
    capsys.readouterr()
    code = main([str(red_folder), str(tmp_path / "missing.mp4")])
    assert code != 0, "a missing video must exit non-zero"
    assert code == 2  # bad input, as every command (docs/contracts.md exit codes)
    err = capsys.readouterr().err
    assert "cannot open video file" in err and len(err.strip().splitlines()) == 1


def test_detector_annotate_draws(red_folder, disk_frame):
    from deploy import LumenDetector
    from deploy.__main__ import annotate

    f = disk_frame(320, 240, 100, 100, 30)
    a = annotate(f, LumenDetector(red_folder).update(f))
    assert a.shape == f.shape and not np.array_equal(a, f)
