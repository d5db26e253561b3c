"""Hostile inputs to ``lumenseg-data`` (issue 31, docs/contracts.md "Hostile inputs"): each row
builds its file here (small on disk), runs the command and asserts the exit code, the one-line
message naming the file, that nothing was written outside ``--out`` (nor ``--out`` itself on a
refusal) and, for the decompression bombs, a peak memory bound (a subprocess under
``RLIMIT_AS``)."""

from __future__ import annotations

import base64
import json
import os
import signal
import struct
import subprocess
import sys
import tempfile
import zipfile
import zlib
from pathlib import Path

import cv2
import numpy as np
import pytest

from lumenseg.data.cli import main as data_main
from lumenseg.data.format import load_dataset, write_case, write_dataset_json
from tests.data.source_files import VIA_HEADER, write_annotated_video, write_flat

H, W = 24, 32
ROOT = Path(__file__).resolve().parents[2]
MEMORY_LIMIT_MB = 600  # address space of the subprocess rows (the import itself needs ~350 MB)


# --- hostile files -------------------------------------------------------------------------------

def png_bomb(h: int, w: int) -> bytes:
    """A PNG whose header declares h x w px (8-bit grey) with only its first rows of data:
    a few hundred bytes that OpenCV would allocate h * w (* 3 in colour) bytes for."""
    def chunk(kind: bytes, data: bytes) -> bytes:
        return (struct.pack(">I", len(data)) + kind + data
                + struct.pack(">I", zlib.crc32(kind + data) & 0xFFFFFFFF))
    ihdr = struct.pack(">IIBBBBB", w, h, 8, 0, 0, 0, 0)
    idat = zlib.compress(b"\0" * (1 + w) * 4, 9)
    return b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", ihdr) + chunk(b"IDAT", idat) + chunk(b"IEND", b"")


def _png(img: np.ndarray) -> bytes:
    return cv2.imencode(".png", img)[1].tobytes()


def _image(h: int = H, w: int = W, seed: int = 0) -> np.ndarray:
    return np.random.default_rng(seed).integers(90, 160, (h, w, 3), dtype=np.uint8)


def _images(folder: Path, names) -> Path:
    folder.mkdir(parents=True, exist_ok=True)
    for k, n in enumerate(names):
        cv2.imwrite(str(folder / n), _image(seed=k))
    return folder


SQUARE = [[2, 2], [9, 2], [9, 9], [2, 9]]


def labelme(d: Path, shapes=None, n: int = 3, **over) -> list[str]:
    """A labelme folder of ``n`` frames (images beside the JSON); frame 0 gets ``over``."""
    _images(d, [f"f_{i:03d}.png" for i in range(n)])
    for i in range(n):
        obj = {"version": "5.4.1", "flags": {}, "imagePath": f"f_{i:03d}.png", "imageData": None,
               "imageHeight": H, "imageWidth": W,
               "shapes": [{"label": "lumen", "points": SQUARE, "shape_type": "polygon"}]}
        if i == 0:
            if shapes is not None:
                obj["shapes"] = shapes
            obj.update(over)
        (d / f"f_{i:03d}.json").write_text(json.dumps(obj))
    return ["import", "labelme", "--src", str(d), "--empty", "empty"]


def labelme_raw(d: Path, text: str) -> list[str]:
    """A labelme folder whose frame 0 JSON is ``text`` as written."""
    argv = labelme(d)
    (d / "f_000.json").write_text(text)
    return argv


def coco(tmp: Path, anns=None, images=None, file_names=None) -> list[str]:
    names = file_names or [f"s{i}.png" for i in range(3)]
    _images(tmp / "images", [f"s{i}.png" for i in range(3)])
    obj = {"images": images or [{"id": i + 1, "file_name": n, "height": H, "width": W}
                                for i, n in enumerate(names)],
           "categories": [{"id": 1, "name": "lumen"}],
           "annotations": anns if anns is not None else [
               {"id": i + 1, "image_id": i + 1, "category_id": 1,
                "segmentation": [[2, 2, 9, 2, 9, 9, 2, 9]]} for i in range(3)]}
    (tmp / "ann.json").write_text(json.dumps(obj))
    return ["import", "coco", "--src", str(tmp / "ann.json"), "--empty", "skip"]


def via_csv(tmp: Path, shape: str, filename: str = "v_0001.png") -> list[str]:
    _images(tmp / "imgs", [f"v_{i:04d}.png" for i in range(1, 4)])
    rows = [VIA_HEADER] + [f'{filename if i == 1 else f"v_{i:04d}.png"},1,"{{}}",1,0,'
                           f'"{shape if i == 1 else SQ_VIA}","{{}}"' for i in (1, 2, 3)]
    (tmp / "via.csv").write_text("\n".join(rows) + "\n")
    return ["import", "via", "--src", str(tmp / "via.csv"), "--images", str(tmp / "imgs"),
            "--empty", "skip"]


SQ_VIA = '{""name"":""polygon"",""all_points_x"":[2,9,9,2],""all_points_y"":[2,2,9,9]}'


def cvat_zip(tmp: Path, labelmap: str = "background:0,0,0::\nlumen:250,50,83::\n",
             stems=None, extra=None) -> list[str]:
    exp = tmp / "exp"
    names = [f"frame_{i:06d}" for i in range(3)]
    _images(exp / "JPEGImages", [f"{n}.jpg" for n in names])
    (exp / "ImageSets" / "Segmentation").mkdir(parents=True)
    (exp / "ImageSets" / "Segmentation" / "default.txt").write_text(
        "\n".join(stems or names) + "\n")
    (exp / "labelmap.txt").write_text(labelmap)
    (exp / "SegmentationClass").mkdir()
    for n in names:
        rgb = np.zeros((H, W, 3), np.uint8)
        rgb[2:10, 2:10] = (250, 50, 83)
        cv2.imwrite(str(exp / "SegmentationClass" / f"{n}.png"), rgb[..., ::-1])
    zp = tmp / "task.zip"
    with zipfile.ZipFile(zp, "w", zipfile.ZIP_DEFLATED) as z:
        for p in sorted(exp.rglob("*")):
            z.write(p, p.relative_to(exp))
        for name, size in (extra or {}).items():  # entries of zeros, streamed (no file on disk)
            zi = zipfile.ZipInfo(name)
            zi.compress_type = zipfile.ZIP_DEFLATED
            with z.open(zi, "w", force_zip64=True) as f:
                block = bytes(1 << 20)
                for _ in range(size >> 20):
                    f.write(block)
    return ["import", "cvat", "--src", str(zp), "--empty", "skip"]


def outside_image(tmp: Path) -> Path:
    """An image outside the export's folder (what a path in the export must not reach)."""
    return _images(tmp / "outside", ["x_0001.png"]) / "x_0001.png"


def zip_declaring(tmp: Path, declared: int) -> list[str]:
    """A valid CVAT zip plus one small stored entry whose header declares ``declared`` bytes."""
    argv = cvat_zip(tmp)
    zp = Path(argv[3])
    with zipfile.ZipFile(zp, "a", zipfile.ZIP_STORED) as z:
        z.writestr("big.bin", b"x" * 64)
    data = bytearray(zp.read_bytes())
    cd = data.rfind(b"PK\x01\x02")  # the last entry's central directory header
    data[cd + 24:cd + 28] = struct.pack("<I", declared)  # its uncompressed size
    zp.write_bytes(bytes(data))
    return argv


# --- rows: (id, build(tmp) -> argv without --out, exit code, substrings of the message) -----------

def _row1_imagedata(tmp):
    return labelme(tmp / "lm", imageData=base64.b64encode(png_bomb(30000, 30000)).decode(),
                   imageHeight=30000, imageWidth=30000)


def _row1_mask(tmp):
    mask = {"label": "lumen", "points": [[0, 0], [5, 5]], "shape_type": "mask",
            "mask": base64.b64encode(png_bomb(30000, 30000)).decode()}
    return labelme(tmp / "lm", shapes=[mask])


def _row1_flat(tmp):
    data = [(_image(seed=i), np.zeros((H, W), np.uint8)) for i in range(3)]
    write_flat(tmp / "flat", data, base="p")
    (tmp / "flat" / "label" / "p_0001.png").write_bytes(png_bomb(30000, 30000))
    return ["import", "flat", "--src", str(tmp / "flat")]


def _row2(n):
    def build(tmp):
        rle = {"counts": [0, n * n], "size": [n, n]}
        return coco(tmp, images=[{"id": 1, "file_name": "s0.png", "height": n, "width": n}],
                    anns=[{"id": 1, "image_id": 1, "category_id": 1, "segmentation": rle}])
    return build


def _row2_size_mismatch(tmp):
    return coco(tmp, anns=[{"id": 7, "image_id": 1, "category_id": 1,
                            "segmentation": {"counts": [0, 1600000000], "size": [40000, 40000]}}])


def _row3_bomb(tmp):
    return cvat_zip(tmp, extra={"big.bin": 16 << 20})  # 16 MiB of zeros: a ~16 KB entry


def _row4_coco(name_of):
    def build(tmp):
        x = outside_image(tmp)
        return coco(tmp, file_names=[name_of(tmp, x), "s1.png", "s2.png"])
    return build


def _row4_cvat(tmp):
    outside_image(tmp)
    return cvat_zip(tmp, stems=["../../../outside/x_0001", "frame_000001", "frame_000002"])


def _row4_symlink(tmp):
    data = [(_image(seed=i), np.zeros((H, W), np.uint8)) for i in range(3)]
    write_flat(tmp / "flat", data, base="p")
    x = outside_image(tmp)
    (tmp / "flat" / "image" / "p_0001.png").unlink()
    (tmp / "flat" / "image" / "p_0001.png").symlink_to(x)
    return ["import", "flat", "--src", str(tmp / "flat")]


def _poly_labelme(pts):
    return lambda tmp: labelme(tmp / "lm", shapes=[{"label": "l", "points": pts,
                                                    "shape_type": "polygon"}])


def _poly_coco(seg):
    return lambda tmp: coco(tmp, anns=[{"id": 5, "image_id": 1, "category_id": 1,
                                        "segmentation": [seg]}])


def _row7_second_video_missing(tmp):
    data = [(_image(seed=i), np.zeros((H, W), np.uint8)) for i in range(3)]
    write_flat(tmp / "flat", data, base="a")
    write_flat(tmp / "flat", data, base="b")
    (tmp / "flat" / "image" / "b_0001.png").unlink()
    (tmp / "flat" / "image" / "b_0001.png").write_bytes(b"not an image")
    return ["import", "flat", "--src", str(tmp / "flat")]


ROWS = [
    # 1: decompression bombs in labelme (embedded image, mask shape) and a flat label
    ("1-labelme-imageData-30000", _row1_imagedata, 2, ["f_000.json", "imageHeight/imageWidth",
                                                      "pixel limit"]),
    ("1-labelme-mask-30000", _row1_mask, 2, ["f_000.json shape 0 key 'mask'", "pixel limit"]),
    ("1-flat-label-30000", _row1_flat, 2, ["p_0001.png", "30000x30000", "pixel limit"]),
    # 2: COCO RLE declaring a huge size
    ("2-coco-rle-40000", _row2(40000), 2, ["ann.json images[0] height/width", "pixel limit"]),
    ("2-coco-rle-60000", _row2(60000), 2, ["ann.json images[0] height/width", "pixel limit"]),
    ("2-coco-rle-size-not-image", _row2_size_mismatch, 2, ["ann.json annotation 7",
                                                          "RLE size [40000, 40000]"]),
    # 3: CVAT zip bomb, and an entry whose header declares 1 GiB
    ("3-cvat-zip-ratio", _row3_bomb, 2, ["task.zip entry 'big.bin'", "zip bomb"]),
    ("3-cvat-zip-declares-1GiB", lambda t: zip_declaring(t, 1 << 30), 2,
     ["task.zip entry 'big.bin'", "1024 MB"]),
    # 4: paths out of the export
    ("4-coco-dotdot", _row4_coco(lambda t, x: "../outside/x_0001.png"), 2,
     ["ann.json: image '../outside/x_0001.png'", "outside"]),
    ("4-coco-absolute", _row4_coco(lambda t, x: str(x)), 2, ["ann.json: image", "outside"]),
    ("4-cvat-stem-dotdot", _row4_cvat, 2, ["default.txt", "../../../outside/x_0001", "outside"]),
    ("4-flat-symlink-out", _row4_symlink, 2, ["p_0001.png: symbolic link", "outside"]),
    # 6: vertices that are not finite, or far outside the image
    ("6-labelme-nan", _poly_labelme([[2, 2], [float("nan"), 2], [9, 9]]), 2,
     ["f_000.json shape 0", "vertex 1", "finite"]),
    ("6-labelme-inf", _poly_labelme([[2, 2], [9, float("inf")], [9, 9]]), 2,
     ["f_000.json shape 0", "vertex 1", "finite"]),
    ("6-labelme-1e12", _poly_labelme([[2, 2], [1e12, 2], [9, 9]]), 2,
     ["f_000.json shape 0", "vertex 1", "far outside"]),
    ("6-coco-nan", _poly_coco([2, 2, 9, 2, float("nan"), 9]), 2,
     ["ann.json annotation 5 polygon 0", "vertex 2", "finite"]),
    ("6-coco-1e12", _poly_coco([2, 2, 9, 2, 9, 1e12]), 2,
     ["ann.json annotation 5 polygon 0", "far outside"]),
    ("6-via-inf", lambda t: via_csv(t, '{""name"":""polygon"",""all_points_x"":[2,9,Infinity],'
                                       '""all_points_y"":[2,2,9]}'), 2,
     ["via.csv line 2", "finite"]),
    ("6-via-circle-r-negative", lambda t: via_csv(t, '{""name"":""circle"",""cx"":5,""cy"":5,'
                                                     '""r"":-1e308}'), 2,
     ["via.csv line 2", "r = -1e+308", ">= 0"]),
    ("6-labelme-mask-negative-points", lambda t: labelme(t / "lm", shapes=[
        {"label": "l", "points": [[-5, -5], [3, 3]], "shape_type": "mask",
         "mask": base64.b64encode(_png(np.full((4, 4), 255, np.uint8))).decode()}]), 2,
     ["f_000.json shape 0", "outside the 32x24 image"]),
    # 7: the second video of an import fails: nothing written
    ("7-second-video-bad-image", _row7_second_video_missing, 2, ["b_0001.png", "not a PNG"]),
    # 8: malformed values that used to end in a traceback
    ("8-labelme-undecodable-imageData", lambda t: labelme(t / "lm", imageData="@@not base64@@"),
     2, ["f_000.json key 'imageData'", "base64"]),
    ("8-labelme-imageData-not-an-image",
     lambda t: labelme(t / "lm", imageData=base64.b64encode(b"garbage" * 10).decode()), 2,
     ["f_000.json key 'imageData'", "not a PNG"]),
    ("8-labelme-shapes-x", lambda t: labelme(t / "lm", shapes=["x"]), 2,
     ["f_000.json shape 0", "must be an object"]),
    ("8-labelme-imagePath-5", lambda t: labelme(t / "lm", imagePath=5), 2,
     ["f_000.json", "'imagePath' = 5"]),
    ("8-via-huge-field", lambda t: via_csv(t, '{""name"":""rect"",""x"":' + "1" * 200_000 + "}"),
     2, ["via.csv line", "field larger than field limit"]),
    ("8-labelme-deeply-nested", lambda t: labelme_raw(t / "lm", "[" * 100_000 + "]" * 100_000), 2,
     ["f_000.json", "nested too deeply"]),
    ("8-coco-rle-count-negative", lambda t: coco(t, anns=[
        {"id": 3, "image_id": 1, "category_id": 1,
         "segmentation": {"counts": [-5, H * W + 5], "size": [H, W]}}]), 2,
     ["ann.json annotation 3", "-5", "non-negative"]),
    ("8-cvat-colour-300", lambda t: cvat_zip(t, "background:0,0,0::\nlumen:300,0,0::\n"), 2,
     ["labelmap.txt line 2", "0..255"]),
    ("8-coco-images-not-a-list", lambda t: (coco(t), (t / "ann.json").write_text(
        '{"images": 5}'))[0], 2, ["ann.json", "'images' list"]),
]
MEMORY_ROWS = {"1-labelme-imageData-30000", "1-labelme-mask-30000", "1-flat-label-30000",
               "2-coco-rle-40000", "2-coco-rle-60000", "3-cvat-zip-ratio"}


def _tree(root: Path) -> set[str]:
    return {str(p.relative_to(root)) for p in root.rglob("*")}


def _tmp_entries() -> set[str]:
    return set(os.listdir(tempfile.gettempdir()))


_CHILD = """
import contextlib, io, json, resource, sys
lim = int(sys.argv[1]) << 20
resource.setrlimit(resource.RLIMIT_AS, (lim, lim))
from lumenseg.data.cli import main
for argv in json.loads(sys.argv[2]):
    with open('/proc/self/clear_refs', 'w') as f:
        f.write('5')  # resets VmHWM, the peak RSS, to the current RSS
    err = io.StringIO()
    with contextlib.redirect_stderr(err):
        rc = main(argv)
    hwm = [ln for ln in open('/proc/self/status') if ln.startswith('VmHWM')]
    print(json.dumps([rc, err.getvalue(), int(hwm[0].split()[1]) / 1024]), flush=True)
"""


def _run_limited(argvs: list[list[str]]) -> list[tuple[int, str, float]]:
    """(exit code, stderr, peak RSS MB) of ``lumenseg-data argv`` for each of ``argvs``, one
    after the other in one subprocess whose address space is limited to MEMORY_LIMIT_MB (the
    peak is VmHWM, reset before each command; ru_maxrss would include the pytest process the
    child was forked from)."""
    env = {**os.environ, "PYTHONPATH": str(ROOT), "OMP_NUM_THREADS": "1"}
    p = subprocess.run([sys.executable, "-c", _CHILD, str(MEMORY_LIMIT_MB), json.dumps(argvs)],
                       capture_output=True, text=True, env=env, timeout=120)
    res = [tuple(json.loads(ln)) for ln in p.stdout.splitlines() if ln.startswith("[")]
    assert len(res) == len(argvs), p.stderr[-2000:]
    return res


@pytest.fixture(scope="module")
def limited(tmp_path_factory):
    """The memory rows, built and run in one limited subprocess: {row id: (folder, files
    before, (exit code, stderr, peak RSS MB))}."""
    rows = {}
    for row_id, build, *_ in ROWS:
        if row_id in MEMORY_ROWS:
            d = tmp_path_factory.mktemp(row_id)
            rows[row_id] = (d, [*build(d), "--out", str(d / "out")], _tree(d))
    tmp_before = _tmp_entries()
    results = _run_limited([argv for _, argv, _ in rows.values()])
    assert not {e for e in _tmp_entries() - tmp_before if e.startswith(("cvat_", ".cvat_"))}
    return {k: (d, before, r) for (k, (d, _, before)), r in zip(rows.items(), results,
                                                                   strict=True)}


@pytest.mark.parametrize("row_id,build,code,needles", ROWS, ids=[r[0] for r in ROWS])
def test_hostile_input(tmp_path, capsys, request, row_id, build, code, needles):
    if row_id in MEMORY_ROWS:
        tmp_path, before, (rc, err, rss) = request.getfixturevalue("limited")[row_id]
        assert rss < 300, f"peak RSS {rss:.0f} MB"
    else:
        argv = build(tmp_path)
        before, tmp_before = _tree(tmp_path), _tmp_entries()
        rc = data_main([*argv, "--out", str(tmp_path / "out")])
        err = capsys.readouterr().err
        assert not {e for e in _tmp_entries() - tmp_before if e.startswith(("cvat_", ".cvat_"))}
    lines = [ln for ln in err.strip().splitlines() if not ln.startswith("warning:")]
    assert rc == code, err
    assert len(lines) == 1 and lines[0].startswith("lumenseg-data: error: "), err
    for n in needles:
        assert n in lines[0], (n, lines[0])
    assert _tree(tmp_path) == before, "files written outside --out (or --out on a refusal)"


def test_vertex_just_outside_is_cut_with_a_warning(tmp_path, caplog):
    argv = labelme(tmp_path / "lm", shapes=[{"label": "l", "points": [[-3, -3], [9, -3], [9, 9],
                                                                       [-3, 9]],
                                             "shape_type": "polygon"}])
    assert data_main([*argv, "--out", str(tmp_path / "out")]) == 0
    assert "f_000.json shape 0: 3 vertex(es) outside the 32x24 image" in caplog.text
    m = cv2.imread(str(tmp_path / "out" / "f" / "masks" / "000000.png"), cv2.IMREAD_GRAYSCALE)
    assert (m[:10, :10] > 0).all() and not (m[:, 10:] > 0).any()  # cut at the border


def test_a_refused_import_removes_the_parents_it_made(tmp_path, capsys):
    argv = _row4_symlink(tmp_path)
    before = _tree(tmp_path)
    assert data_main([*argv, "--out", str(tmp_path / "new" / "sets" / "out")]) == 2
    assert "symbolic link" in capsys.readouterr().err
    assert _tree(tmp_path) == before


def test_pixel_limit_is_configurable(tmp_path, capsys):
    argv = labelme(tmp_path / "lm")
    rc = data_main([*argv, "--out", str(tmp_path / "out"), "--max-pixels", "100"])
    assert rc == 2 and "exceeds the pixel limit of 0.0001 MP" in capsys.readouterr().err
    assert not (tmp_path / "out").exists()
    assert data_main([*argv, "--out", str(tmp_path / "out"), "--max-pixels", str(H * W)]) == 0


def _case(root: Path, cid: str, n: int) -> None:
    write_case(root, cid, [_image(seed=i) for i in range(n)], [np.zeros((H, W), np.uint8)] * n,
               {"source": "test"})


def test_import_into_existing_dataset_is_whole_cases_and_never_replaces(tmp_path, capsys):
    ds = tmp_path / "ds"
    _case(ds, "a", 3)
    write_dataset_json(ds, "mine", ["a"], source="test")
    before = {p: p.read_bytes() for p in ds.rglob("*") if p.is_file()}
    data = [(_image(seed=i), np.zeros((H, W), np.uint8)) for i in range(5)]
    write_flat(tmp_path / "flat", data, base="a")       # a case named like the existing one
    argv = ["import", "flat", "--src", str(tmp_path / "flat"), "--out", str(ds)]
    assert data_main(argv) == 2
    assert "case(s) ['a'] already exist" in capsys.readouterr().err
    assert {p: p.read_bytes() for p in ds.rglob("*") if p.is_file()} == before  # 3 frames kept
    # a failing second video: the first is not added either
    write_flat(tmp_path / "flat2", data, base="b")
    write_flat(tmp_path / "flat2", data, base="c")
    (tmp_path / "flat2" / "label" / "c_0002.png").write_bytes(b"junk")
    assert data_main(["import", "flat", "--src", str(tmp_path / "flat2"), "--out", str(ds)]) == 2
    assert {p: p.read_bytes() for p in ds.rglob("*") if p.is_file()} == before
    # --overwrite replaces it, and the name and other cases of the dataset stay
    _case(ds, "z", 3)
    write_dataset_json(ds, "mine", ["a", "z"], source="test")
    assert data_main([*argv, "--overwrite"]) == 0
    d = load_dataset(ds)
    assert d.meta["name"] == "mine" and [c.case_id for c in d.cases] == ["a", "z"]
    assert len(d.case("a").frames) == 5 and len(d.case("z").frames) == 3
    assert not [p for p in tmp_path.iterdir() if ".import-" in p.name]


def test_sigterm_during_extraction_leaves_nothing(tmp_path, monkeypatch):
    import lumenseg.data.annotation_import as ai

    real = ai.extract_zip

    def extract_then_signal(src, dest):
        real(src, dest)
        assert any(dest.iterdir())  # extracted under the import's own temporary folder
        assert str(dest).startswith(str(tmp_path / ".out.import-"))
        os.kill(os.getpid(), signal.SIGTERM)

    monkeypatch.setattr(ai, "extract_zip", extract_then_signal)
    argv = cvat_zip(tmp_path)
    before = _tree(tmp_path)
    with pytest.raises(SystemExit) as e:
        data_main([*argv, "--out", str(tmp_path / "out")])
    assert e.value.code == 128 + signal.SIGTERM
    assert _tree(tmp_path) == before
    assert signal.getsignal(signal.SIGTERM) is signal.SIG_DFL


def test_jpeg_named_png_fails_the_check(tmp_path, capsys):
    ds = tmp_path / "ds"
    _case(ds, "a", 3)
    write_dataset_json(ds, "d", ["a"])
    p = ds / "a" / "images" / "000001.png"
    p.write_bytes(cv2.imencode(".jpg", _image())[1].tobytes())
    assert data_main(["check", str(ds)]) == 2
    out = capsys.readouterr().out
    assert f"ERROR: {p}: a JPEG file named .png" in out


def test_check_refuses_a_symlink_out_of_the_dataset(tmp_path, capsys):
    ds = tmp_path / "ds"
    _case(ds, "a", 3)
    write_dataset_json(ds, "d", ["a"])
    x = outside_image(tmp_path)
    p = ds / "a" / "images" / "000001.png"
    p.unlink()
    p.symlink_to(x)
    assert data_main(["check", str(ds)]) == 2
    assert f"ERROR: {p}: symbolic link to {x}, outside the case folder" in capsys.readouterr().out


def test_check_refuses_an_oversized_png_from_its_header(tmp_path, capsys):
    ds = tmp_path / "ds"
    _case(ds, "a", 3)
    write_dataset_json(ds, "d", ["a"])
    (ds / "a" / "masks" / "000002.png").write_bytes(png_bomb(30000, 30000))
    assert data_main(["check", str(ds)]) == 2
    assert "30000x30000 px = 900.0 MP exceeds the pixel limit" in capsys.readouterr().out


def test_video_import_second_case_failure_leaves_no_output(tmp_path, capsys):
    data = [(_image(seed=i), np.full((H, W), 255 * (i % 2), np.uint8)) for i in range(4)]
    vid, masks = write_annotated_video(tmp_path, data, "frame_{:04d}.png", skip=1)
    (masks / "frame_0003.png").write_bytes(b"junk")  # the second run's mask is unreadable
    before = _tree(tmp_path)
    rc = data_main(["import", "video", "--video", str(vid), "--masks", str(masks), "--out",
                    str(tmp_path / "out")])
    assert rc == 2 and "frame_0003.png" in capsys.readouterr().err
    assert _tree(tmp_path) == before
