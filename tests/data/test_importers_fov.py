"""Every importer clears labels outside the field of view, records it in case.json, and the
training label path (SequenceDataset) clears them again from that record."""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np
import pytest

from deploy.fov.shapes import circle_fov, fov_from_spec, octagon_fov
from lumenseg.data.case_fov import case_fov_mask, parse_fov_option
from lumenseg.data.check import check_dataset
from lumenseg.data.cli import main as data_main
from lumenseg.data.dataset import SequenceDataset
from lumenseg.data.format import DatasetError, load_dataset, read_mask, write_case
from tests.data.source_files import (
    write_annotated_video,
    write_cvc,
    write_flat,
    write_via_rects,
)

H, W = 72, 96


def _true_fov(kind):
    c = ((W - 1) / 2, (H - 1) / 2)
    return circle_fov((H, W), *c, 40) if kind == "circle" else octagon_fov((H, W), *c, 36)


def _frames(n, kind="circle"):
    """Lit textured frames with a black border outside the FOV, and labels that run into it."""
    fov = _true_fov(kind)
    out = []
    for i in range(n):
        rng = np.random.default_rng(i)
        img = cv2.GaussianBlur(rng.integers(120, 200, (H, W, 3), dtype=np.uint8), (0, 0), 1.0)
        img[fov == 0] = 0
        m = np.zeros((H, W), np.uint8)
        m[20:52, 0:40 + i] = 255  # the lumen drawn to the frame's left edge, across the border
        out.append((img, m))
    return out, fov


def _assert_cleared(case, fov, n):
    inside_pixels = 0
    for f in range(n):
        m = read_mask(case.mask_path(f))
        assert not (m & (1 - fov)).any()  # nothing outside the FOV is lumen
        inside_pixels += int(m.sum())
    assert inside_pixels > 0  # ...and the part inside is kept
    rec = case.meta["fov"]
    assert rec["source"] == "detected" and rec["kind"] == "polygon"
    got = fov_from_spec(rec, (H, W))
    assert (got & fov).sum() / (got | fov).sum() > 0.93
    assert 0.4 < rec["fraction"] < 0.9


def test_video_importer_detects_the_fov_per_video(tmp_path):
    data, fov = _frames(4, "circle")
    # frame 1 not annotated: two cases from one video, one FOV for both
    vid, masks = write_annotated_video(tmp_path, data, "{}.png", skip=1)
    out = tmp_path / "out"
    assert data_main(["import", "video", "--video", str(vid), "--masks", str(masks),
                      "--out", str(out), "--case", "v"]) in (0, 2)
    ds = load_dataset(out)
    assert [c.case_id for c in ds.cases] == ["v_part0", "v_part1"]
    for c in ds.cases:
        _assert_cleared(c, fov, len(c.frames))
    assert ds.cases[0].meta["fov"] == ds.cases[1].meta["fov"]


def test_flat_importer_octagon_and_fov_none(tmp_path):
    data, fov = _frames(3, "octagon")
    src = write_flat(tmp_path / "flat", data)
    assert data_main(["import", "flat", "--src", str(src), "--out", str(tmp_path / "a")]) == 0
    c = load_dataset(tmp_path / "a").cases[0]
    _assert_cleared(c, fov, 3)
    assert len(c.meta["fov"]["points"]) <= 40  # an octagon's outline: vertices, not every pixel
    assert data_main(["import", "flat", "--src", str(src), "--out", str(tmp_path / "b"),
                      "--fov", "none"]) == 0
    c = load_dataset(tmp_path / "b").cases[0]
    assert c.meta["fov"] is None
    np.testing.assert_array_equal(read_mask(c.mask_path(0)), data[0][1] > 0)  # as drawn


def test_cvc_importer_one_fov_per_image_size(tmp_path):
    data, fov = _frames(3, "circle")
    src = write_cvc(tmp_path / "cvc", data)
    big = cv2.resize(data[0][0], (2 * W, 2 * H), interpolation=cv2.INTER_NEAREST)
    cv2.imwrite(str(src / "bbdd" / "4.bmp"), big)  # another scope's size: its own case and FOV
    cv2.imwrite(str(src / "gtlumen" / "4.bmp"), np.full((2 * H, 2 * W), 255, np.uint8))
    out = tmp_path / "out"
    assert data_main(["import", "cvc", "--src", str(src), "--out", str(out)]) in (0, 2)
    ds = load_dataset(out)
    assert [c.case_id for c in ds.cases] == ["cvc_part0", "cvc_part1"]
    _assert_cleared(ds.cases[0], fov, 3)
    m = read_mask(ds.cases[1].mask_path(0))
    assert m.shape == (2 * H, 2 * W) and 0.4 < m.mean() < 0.9  # cleared by its own FOV


def test_a_given_fov_spec_and_a_camera_config_file(tmp_path):
    data, _ = _frames(3, "circle")
    src = write_flat(tmp_path / "flat", data, base="p")
    cam = tmp_path / "scope.yaml"
    cam.write_text("name: scope1\nfov: {kind: circle, cx: 47.5, cy: 35.5, r: 30}\n")
    assert data_main(["import", "flat", "--src", str(src), "--out", str(tmp_path / "o"),
                      "--fov", str(cam)]) == 0
    c = load_dataset(tmp_path / "o").cases[0]
    assert c.meta["fov"]["source"] == "given" and c.meta["fov"]["r"] == 30
    given = circle_fov((H, W), 47.5, 35.5, 30)
    assert not (read_mask(c.mask_path(2)) & (1 - given)).any()
    assert parse_fov_option('{"kind": "octagon", "r": 20}')["kind"] == "octagon"
    for bad in ('{"kind": "hexagon"}', '{"r": 3}', "nofile.yaml", "{oops"):
        with pytest.raises(DatasetError, match="fov"):
            parse_fov_option(bad)


def test_annotation_importer_records_the_fov(tmp_path):
    data, fov = _frames(3, "octagon")
    for i, (img, _) in enumerate(data):
        cv2.imwrite(str(tmp_path / f"clip_{i:04d}.png"), img)
    # a rectangle drawn across the border
    write_via_rects(tmp_path / "via.csv", [(f"clip_{i:04d}.png", 0, 20, 40, 30) for i in range(3)])
    out = tmp_path / "out"
    assert data_main(["import", "via", "--src", str(tmp_path / "via.csv"), "--out", str(out),
                      "--empty", "skip"]) == 0
    c = load_dataset(out).cases[0]
    _assert_cleared(c, fov, 3)
    assert c.meta["fov_fraction"] == c.meta["fov"]["fraction"]


def test_training_labels_are_cleared_from_the_case_record(tmp_path):
    """A mask edited after the import (lumen painted into the border) is cleared at training."""
    data, fov = _frames(2, "circle")
    spec = {"kind": "circle", "cx": (W - 1) / 2, "cy": (H - 1) / 2, "r": 40, "source": "given"}
    write_case(tmp_path, "imp", [d[0] for d in data], [np.full((H, W), 1, np.uint8)] * 2,
               {"source": "flat", "fov": spec})
    write_case(tmp_path, "syn", [d[0] for d in data], [np.full((H, W), 1, np.uint8)] * 2,
               {"source": "synthetic", "camera": {"border": "octagon", "border_radius": 0.8}})
    write_case(tmp_path, "raw", [d[0] for d in data], [np.full((H, W), 1, np.uint8)] * 2,
               {"source": "video", "fov": None})
    (tmp_path / "dataset.json").write_text(json.dumps({"format_version": 1, "name": "t",
                                                       "cases": ["imp", "syn", "raw"]}))
    ds = load_dataset(tmp_path)
    sd = SequenceDataset(ds.cases, n_frames=1, image_size=(H, W))
    got = {it["case"]: it["mask"][0].numpy() for it in (sd[i] for i in range(len(sd)))}
    np.testing.assert_array_equal(got["imp"], fov)
    syn = case_fov_mask(ds.case("syn").meta, (H, W))
    assert syn is not None and 0.5 < syn.mean() < 1.0
    np.testing.assert_array_equal(got["syn"], syn)
    assert got["raw"].all()  # no FOV known: the label as stored
    small = SequenceDataset(ds.cases, n_frames=1, image_size=32)[0]["mask"][0].numpy()
    assert small[0, 0] == 0 and small[16, 16] == 1  # cleared at full size, then resized
    rep = check_dataset(tmp_path, n_frames=1)  # the check says so, as a warning
    outside = [p for p in rep.problems if "outside the field of view" in p.message]
    assert rep.ok and {Path(p.path).parts[-3] for p in outside} == {"imp", "syn"}
