"""The detector feeds the network exactly what training fed it: same frame -> same window."""

import numpy as np

from deploy import LumenDetector
from deploy.preprocess import preprocess_window
from deploy.sources import read_image
from lumenseg.data.dataset import SequenceDataset
from lumenseg.data.format import load_dataset
from tests.helpers.data import make_toy_dataset


def test_detector_window_equals_training_sample(tmp_path, make_red):
    root = make_toy_dataset(tmp_path / "data", n_cases=2, n_frames=5, size=(48, 64), seed=3)
    case = load_dataset(root).cases[1]
    make_red(tmp_path / "m", h=32, w=32)
    det = LumenDetector(tmp_path / "m")
    seen = []
    real_predict = det.predict
    det.predict = lambda x: (seen.append(x.copy()), real_predict(x))[1]
    for f in case.frames:
        det.update(read_image(case.image_path(f)))
    ds = SequenceDataset([case], n_frames=3, image_size=32)
    assert len(seen) == len(ds) == 5
    for i in range(len(ds)):
        train_x = ds[i]["frames"].numpy()
        assert train_x.shape == (3, 3, 32, 32) and seen[i].shape == (1, 3, 3, 32, 32)
        np.testing.assert_array_equal(seen[i][0], train_x)  # bit-identical
    # and both equal the documented contract applied to [t-2, t-1, t] (frame 0 repeated)
    frames = [read_image(case.image_path(f)) for f in case.frames]
    np.testing.assert_array_equal(seen[1][0], preprocess_window([frames[0], frames[0], frames[1]],
                                                                32)[0])
    assert not np.array_equal(seen[3][0, 0], seen[3][0, 2])
