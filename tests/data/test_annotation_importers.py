"""The VIA / labelme / COCO / CVAT importers on small files written in each tool's export format."""

import base64
import json
import zipfile

import cv2
import numpy as np
import pytest

from deploy.fov.shapes import circle_fov
from lumenseg.data.annotations.frame import Frame, rasterise
from lumenseg.data.cli import main as data_main
from lumenseg.data.format import load_dataset, read_mask
from tests.data.source_files import write_via_rects

H, W = 24, 32


def _images(folder, names, border=False):
    folder.mkdir(parents=True, exist_ok=True)
    rng = np.random.default_rng(0)
    for n in names:
        img = rng.integers(90, 160, (H, W, 3), dtype=np.uint8)
        if border:
            img[circle_fov((H, W), (W - 1) / 2, (H - 1) / 2, 11) == 0] = 0
        cv2.imwrite(str(folder / n), img)


def _box(x0, y0, x1, y1):
    m = np.zeros((H, W), np.uint8)
    m[y0:y1, x0:x1] = 1
    return m


def test_rasterise_merges_regions_and_is_pixel_exact():
    sq = np.array([[2, 2], [9, 2], [9, 9], [2, 9]], float)
    fr = Frame("a.png", polygons=[sq], masks=[_box(20, 0, 24, 3)])
    m = rasterise(fr, (H, W))
    expect = _box(2, 2, 10, 10) | _box(20, 0, 24, 3)  # fillPoly includes the boundary pixels
    np.testing.assert_array_equal(m, expect)


VIA_CSV = """filename,file_size,file_attributes,region_count,region_id,region_shape_attributes,region_attributes
clip_0001.png,1000,"{}",2,0,"{""name"":""polygon"",""all_points_x"":[2,9,9,2],""all_points_y"":[2,2,9,9]}","{""type"":""lumen""}"
clip_0001.png,1000,"{}",2,1,"{""name"":""rect"",""x"":20,""y"":4,""width"":4,""height"":4}","{""type"":""lumen""}"
clip_0002.png,1000,"{}",1,0,"{""name"":""polygon"",""all_points_x"":[3,10,10,3],""all_points_y"":[3,3,10,10]}","{""type"":""lumen""}"
clip_0003.png,1000,"{}",0,0,"{}","{}"
clip_0004.png,1000,"{}",1,0,"{""name"":""circle"",""cx"":16,""cy"":12,""r"":4}","{""type"":""lumen""}"
"""


@pytest.mark.parametrize("empty,cases", [("skip", {"clip_part0": 2, "clip_part1": 1}),
                                         ("empty", {"clip": 4})])
def test_via_csv_empty_policy_and_case_json(tmp_path, empty, cases):
    _images(tmp_path / "imgs", [f"clip_{i:04d}.png" for i in range(1, 5)])
    (tmp_path / "via.csv").write_text(VIA_CSV)
    out = tmp_path / "out"
    rc = data_main(["import", "via", "--src", str(tmp_path / "via.csv"), "--images",
                    str(tmp_path / "imgs"), "--out", str(out), "--empty", empty])
    assert rc in (0, 2)  # 2: the check flags cases of < 3 frames for the three-frame model
    ds = load_dataset(out)
    assert {c.case_id: len(c.frames) for c in ds.cases} == cases
    c0 = ds.cases[0]
    np.testing.assert_array_equal(read_mask(c0.mask_path(0)), _box(2, 2, 10, 10) | _box(20, 4, 25, 9))
    assert c0.meta["source"] == "via" and c0.meta["source_files"][:2] == ["clip_0001.png",
                                                                          "clip_0002.png"]
    assert c0.meta["region_counts"][:2] == [2, 1] and c0.meta["empty_frames"] == empty
    if empty == "empty":
        assert c0.meta["region_counts"][2] == 0 and read_mask(c0.mask_path(2)).sum() == 0


def test_via_json_project_and_label_filter(tmp_path):
    _images(tmp_path, ["v_01.png", "v_02.png", "v_03.png"])
    reg = {"shape_attributes": {"name": "polygon", "all_points_x": [2, 9, 9, 2],
                                "all_points_y": [2, 2, 9, 9]}, "region_attributes": {"c": "lumen"}}
    tool = {"shape_attributes": {"name": "rect", "x": 20, "y": 4, "width": 4, "height": 4},
            "region_attributes": {"c": "tool"}}
    meta = {f"v_0{i}.png100": {"filename": f"v_0{i}.png", "size": 100, "regions": [reg, tool],
                               "file_attributes": {}} for i in (1, 2, 3)}
    (tmp_path / "p.json").write_text(json.dumps({"_via_settings": {}, "_via_img_metadata": meta,
                                                 "_via_attributes": {}}))
    out = tmp_path / "out"
    assert data_main(["import", "via", "--src", str(tmp_path / "p.json"), "--out", str(out),
                      "--empty", "skip", "--label", "lumen", "--case", "pt"]) == 0
    c = load_dataset(out).case("pt")
    assert c.meta["region_counts"] == [1, 1, 1]
    np.testing.assert_array_equal(read_mask(c.mask_path(1)), _box(2, 2, 10, 10))


def test_labelme_polygon_rectangle_mask_and_embedded_image(tmp_path):
    d = tmp_path / "lm"
    _images(d, ["f_000.png", "f_001.png", "f_002.png"])
    m = np.ones((4, 4), np.uint8) * 255
    ok, png = cv2.imencode(".png", m)
    for i in range(3):
        shapes = [{"label": "lumen", "points": [[2, 2], [9, 2], [9, 9], [2, 9]], "group_id": None,
                   "description": "", "shape_type": "polygon", "flags": {}, "mask": None}]
        if i == 1:
            shapes.append({"label": "lumen", "points": [[20, 4], [23, 7]], "group_id": None,
                           "shape_type": "mask", "flags": {},
                           "mask": base64.b64encode(png.tobytes()).decode()})
        if i == 2:
            shapes = []  # an image opened in labelme but not annotated
        obj = {"version": "5.4.1", "flags": {}, "shapes": shapes, "imagePath": f"f_00{i}.png",
               "imageData": None, "imageHeight": H, "imageWidth": W}
        if i == 0:
            obj["imageData"] = base64.b64encode((d / "f_000.png").read_bytes()).decode()
            obj["imagePath"] = "../elsewhere/f_000.png"
        (d / f"f_00{i}.json").write_text(json.dumps(obj))
    out = tmp_path / "out"
    assert data_main(["import", "labelme", "--src", str(d), "--out", str(out), "--empty",
                      "empty"]) == 0
    c = load_dataset(out).case("f")
    assert c.meta["region_counts"] == [1, 2, 0]
    np.testing.assert_array_equal(read_mask(c.mask_path(1)), _box(2, 2, 10, 10) | _box(20, 4, 24, 8))


def test_coco_polygon_and_rle(tmp_path):
    from pycocotools import mask as cocomask

    _images(tmp_path / "images", [f"s{i}.png" for i in range(3)])
    rle_c = cocomask.encode(np.asfortranarray(_box(4, 5, 12, 15)))
    rle_c["counts"] = rle_c["counts"].decode()  # what a COCO JSON holds
    # uncompressed RLE (iscrowd=1): column-major run lengths, starting with background:
    # 0 background, then columns 0-1 lumen (2 H pixels), then the rest background
    runs = [0, 2 * H, H * W - 2 * H]
    coco = {"images": [{"id": i + 1, "file_name": f"s{i}.png", "height": H, "width": W}
                       for i in range(3)],
            "categories": [{"id": 1, "name": "lumen"}, {"id": 2, "name": "polyp"}],
            "annotations": [
                {"id": 1, "image_id": 1, "category_id": 1, "iscrowd": 0,
                 "segmentation": [[2, 2, 9, 2, 9, 9, 2, 9]], "area": 64, "bbox": [2, 2, 7, 7]},
                {"id": 2, "image_id": 2, "category_id": 1, "iscrowd": 1, "segmentation": rle_c},
                {"id": 3, "image_id": 3, "category_id": 1, "iscrowd": 1,
                 "segmentation": {"counts": runs, "size": [H, W]}},
                {"id": 4, "image_id": 3, "category_id": 2, "iscrowd": 0,
                 "segmentation": [[20, 4, 23, 4, 23, 7, 20, 7]]}]}
    (tmp_path / "ann.json").write_text(json.dumps(coco))
    out = tmp_path / "out"
    assert data_main(["import", "coco", "--src", str(tmp_path / "ann.json"), "--out", str(out),
                      "--empty", "skip", "--label", "lumen"]) == 0
    c = load_dataset(out).case("s")
    np.testing.assert_array_equal(read_mask(c.mask_path(0)), _box(2, 2, 10, 10))
    np.testing.assert_array_equal(read_mask(c.mask_path(1)), _box(4, 5, 12, 15))
    np.testing.assert_array_equal(read_mask(c.mask_path(2)), _box(0, 0, 2, H))


def test_cvat_segmentation_mask_zip(tmp_path):
    exp = tmp_path / "exp"
    names = [f"frame_{i:06d}" for i in range(4)]
    _images(exp / "JPEGImages", [f"{n}.jpg" for n in names])
    (exp / "ImageSets" / "Segmentation").mkdir(parents=True)
    (exp / "ImageSets" / "Segmentation" / "default.txt").write_text("\n".join(names) + "\n")
    (exp / "labelmap.txt").write_text("# label:color_rgb:parts:actions\nbackground:0,0,0::\n"
                                      "lumen:250,50,83::\ntool:51,221,255::\n")
    (exp / "SegmentationClass").mkdir()
    for i, n in enumerate(names):
        rgb = np.zeros((H, W, 3), np.uint8)
        if i != 2:  # frame 2: background only = not annotated
            rgb[_box(2 + i, 2, 10 + i, 10) > 0] = (250, 50, 83)
            rgb[_box(20, 4, 24, 8) > 0] = (51, 221, 255)
        cv2.imwrite(str(exp / "SegmentationClass" / f"{n}.png"), rgb[..., ::-1])
    zp = tmp_path / "task.zip"
    with zipfile.ZipFile(zp, "w") as z:
        for p in exp.rglob("*"):
            z.write(p, p.relative_to(exp))
    out = tmp_path / "out"
    rc = data_main(["import", "cvat", "--src", str(zp), "--out", str(out), "--empty", "skip",
                    "--label", "lumen"])
    assert rc == 2  # frame 3 alone is a case of 1 frame: the check reports it
    ds = load_dataset(out)
    assert {c.case_id: len(c.frames) for c in ds.cases} == {"frame_part0": 2, "frame_part1": 1}
    np.testing.assert_array_equal(read_mask(ds.case("frame_part0").mask_path(1)), _box(3, 2, 11, 10))


def test_fov_border_is_never_lumen_in_labels(tmp_path):
    _images(tmp_path, ["b_1.png", "b_2.png", "b_3.png"], border=True)
    # a rectangle that spills over the whole frame, border included
    write_via_rects(tmp_path / "b.csv", [(f"b_{i}.png", 0, 0, W, H) for i in (1, 2, 3)])
    out = tmp_path / "out"
    assert data_main(["import", "via", "--src", str(tmp_path / "b.csv"), "--out", str(out),
                      "--empty", "skip"]) == 0
    c = load_dataset(out).case("b")
    m = read_mask(c.mask_path(0))
    assert m[0, 0] == 0 and m[H // 2, W // 2] == 1 and m.sum() < 0.8 * H * W
    assert 0.4 < c.meta["fov_fraction"] < 0.8


def test_bad_input_is_exit_2_with_the_file_named(tmp_path, capsys):
    (tmp_path / "x.csv").write_text("a,b\n1,2\n")
    rc = data_main(["import", "via", "--src", str(tmp_path / "x.csv"), "--out",
                    str(tmp_path / "o"), "--empty", "skip"])
    assert rc == 2 and "x.csv" in capsys.readouterr().err
    assert not (tmp_path / "o").exists()


@pytest.mark.parametrize("tool,content", [("coco", '{"images": [{"id": 1}]}'),
                                          ("via", '{"a": {"filename": "x_1.png", "regions": [{}]}}'),
                                          ("cvat", "not a zip")])
def test_malformed_exports_are_one_line_errors(tmp_path, capsys, tool, content):
    src = tmp_path / ("a.zip" if tool == "cvat" else "a.json")
    src.write_text(content)
    rc = data_main(["import", tool, "--src", str(src), "--out", str(tmp_path / "o"), "--empty",
                    "skip"])
    err = capsys.readouterr().err
    assert rc == 2 and str(src) in err and len(err.strip().splitlines()) == 1


def test_labelled_stills_import_as_still_cases_that_pass_the_check(tmp_path, capsys):
    """Frames labelled one by one (other stems, e.g. every 50th frame of a video): each is a
    one-frame case marked "still", which the MF window repeats; the import exits 0."""
    d = tmp_path / "st"
    _images(d, ["a_0.png", "b_0.png"])
    for n in ("a", "b"):
        obj = {"version": "5.4.1", "flags": {}, "imagePath": f"{n}_0.png", "imageData": None,
               "imageHeight": H, "imageWidth": W,
               "shapes": [{"label": "lumen", "points": [[2, 2], [9, 2], [9, 9]], "group_id": None,
                           "shape_type": "polygon", "flags": {}, "mask": None}]}
        (d / f"{n}_0.json").write_text(json.dumps(obj))
    out = tmp_path / "out"
    assert data_main(["import", "labelme", "--src", str(d), "--out", str(out), "--empty",
                      "empty"]) == 0
    assert "stills: 2" in capsys.readouterr().out
    ds = load_dataset(out)
    assert [c.meta["still"] for c in ds.cases] == [True, True]
    assert all(c.frames == [0] for c in ds.cases)
