"""lumenseg-train (the Hydra main): a bad input exits non-zero with a message naming it."""

from __future__ import annotations

import sys

import pytest

from lumenseg.training.cli import main

pytestmark = pytest.mark.cli  # lumenseg-train's main, in-process (`make test-fast` skips them)


def test_cli_missing_dataset_exits_2(tmp_path, monkeypatch, capsys) -> None:
    missing = tmp_path / "nope"
    monkeypatch.setattr(sys, "argv", ["lumenseg-train", f"data.root={missing}",
                                      f"runs_dir={tmp_path / 'runs'}", "train.progress=false"])
    with pytest.raises(SystemExit) as e:
        main()
    assert e.value.code == 2  # bad input (docs/contracts.md, exit codes)
    err = capsys.readouterr().err
    assert "lumenseg-train: error:" in err and str(missing) in err


def test_cli_trains_one_epoch(toy_root, tmp_path, monkeypatch) -> None:
    runs = tmp_path / "runs"
    monkeypatch.setattr(sys, "argv", [
        "lumenseg-train", f"data.root={toy_root}", f"runs_dir={runs}", "name=cli",
        "data.image_size=32", "model.filters=[4,8]", "data.workers=0", "train.max_epochs=1",
        "train.progress=false"])
    main()
    assert (runs / "cli" / "sf" / "final" / "checkpoint_final.pt").is_file()
