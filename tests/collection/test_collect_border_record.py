"""lumenseg-collect records the rig camera's border, so the collected labels, training and
evaluation read the one field of view (deploy.fov.shapes.scope_border via case_fov_mask)."""

from __future__ import annotations

import numpy as np

from deploy.fov.shapes import scope_border
from lumenseg.collection.collect import border_record
from lumenseg.data.case_fov import case_fov_mask


def test_border_record_round_trips_to_the_renderers_fov():
    assert border_record({"border": "none"}) == {} and border_record(None) == {}
    meta = border_record({"border": "octagon", "border_radius": 0.8, "width": 64})
    fov = case_fov_mask(meta, (48, 64))
    np.testing.assert_array_equal(fov, ~scope_border((48, 64), "octagon", 0.8))
    assert 0 < fov.mean() < 1
