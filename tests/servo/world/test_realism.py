"""Appearance for real frames (servo.world.realism), the renderer's FOV border and synth's shares."""

import numpy as np
import pytest

from deploy.fov.shapes import scope_border
from deploy.sources import read_image
from lumenseg.data.augment import make_augmenter
from lumenseg.data.format import load_dataset, read_mask
from lumenseg.data.synth import synthesize
from servo.world.phantom import paper_phantom
from servo.world.realism import Realism, apply_realism
from servo.world.render import Renderer
from tests.helpers.config import compose

EFFECTS = [f for f in Realism.__dataclass_fields__ if f != "p"]


def _scene(h=96, w=128):
    img = np.full((h, w, 3), 170, np.uint8)
    mask = np.zeros((h, w), np.uint8)
    mask[38:58, 54:74] = 1
    img[mask > 0] = 15
    return img, mask


@pytest.mark.parametrize("effect", EFFECTS)
def test_each_effect_changes_the_image_and_keeps_the_label_physical(effect):
    img, mask = _scene()
    only = {f: (1.0 if f == effect else 0.0) for f in EFFECTS}
    out, m = apply_realism(img, mask, np.random.default_rng(3), only)
    assert out.shape == img.shape and out.dtype == np.uint8 and not np.array_equal(out, img)
    if effect in ("tool", "border"):
        assert m.sum() <= mask.sum() and not (m & (1 - mask)).any()  # only ever removes lumen
    else:
        np.testing.assert_array_equal(m, mask)
    if effect == "border":  # the frame's corners are outside every border drawn
        assert out[0, 0].max() == 0 and out[-1, -1].max() == 0
    if effect == "specular":  # highlights on the wall only
        assert (out[mask > 0] == img[mask > 0]).all()


def test_off_is_identity_and_same_seed_same_output():
    img, mask = _scene()
    out, m = apply_realism(img, mask, np.random.default_rng(0), {"p": 0.0})
    np.testing.assert_array_equal(out, img)
    a = apply_realism(img, mask, np.random.default_rng(5))[0]
    b = apply_realism(img, mask, np.random.default_rng(5))[0]
    np.testing.assert_array_equal(a, b)
    with pytest.raises(ValueError, match="realism"):
        apply_realism(img, mask, np.random.default_rng(0), {"glare": 1.0})


def test_augmenter_applies_realism_to_the_whole_window():
    aug = make_augmenter({"enabled": True, "rot90": False, "flip": False, "gamma": None,
                          "zoom": 0.0, "hue": 0.0, "brightness": 0.0, "contrast": 0.0,
                          "saturation": 0.0, "realism": 1.0}, n_frames=3)
    img, mask = _scene()
    frames, m = aug([img.copy(), img.copy(), img.copy()], mask, seed=11)
    assert not np.array_equal(frames[-1], img)
    assert all(np.array_equal(f, frames[-1]) for f in frames)  # one draw for the window


@pytest.mark.parametrize("kind", ["circle", "octagon"])
@pytest.mark.parametrize("radius", [0.72, 0.95])
def test_scope_border_blackens_the_corners_and_keeps_the_center(kind, radius):
    for shape in ((240, 320), (48, 64), (100, 100)):
        out = scope_border(shape, kind, radius)
        assert out[0, 0] and out[-1, -1] and not out[shape[0] // 2, shape[1] // 2]


def test_renderer_border_is_black_and_never_lumen():
    ph = paper_phantom("A", seed=0)
    r = Renderer(ph, 64, 48, artefacts=False, border="circle", border_radius=0.8)
    p, rot = ph.points[10], np.stack([ph.normals[10], np.cross(ph.tangents[10], ph.normals[10]),
                                      ph.tangents[10]], 1)
    res = r.render(p, rot)
    assert res.image_rgb[0, 0].max() == 0 and res.mask[0, 0] == 0 and res.mask[24, 32] == 1
    with pytest.raises(ValueError, match="border"):
        Renderer(ph, 64, 48, border="square")


def test_synth_uses_border_and_realism_in_their_share_of_cases(tmp_path):
    over = [f"out={tmp_path / 'd'}", "cases=4", "frames=2", "test_cases=1", "camera.width=48",
            "camera.height=36", "border.share=0.5", "realism.share=0.5"]
    synthesize(compose("synth", *over))
    ds = load_dataset(tmp_path / "d")
    bordered = [c for c in ds.cases if c.meta["camera"].get("border", "none") != "none"]
    real = [c for c in ds.cases if c.meta["realism"]]
    assert 0 < len(bordered) < 4 or 0 < len(real) < 4
    for c in bordered:
        assert read_image(c.image_path(0))[0, 0].max() <= 20 and read_mask(c.mask_path(0))[0, 0] == 0
