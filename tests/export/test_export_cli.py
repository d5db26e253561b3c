from pathlib import Path

import pytest

from deploy.plumbing.commands import run_command
from lumenseg.export.task import run_export
from tests.helpers.config import compose


def _cfg(overrides):
    # runtimes=fp32: OpenVINO stays out of this process (see test_export_runtimes.py)
    return compose("export", "runtimes=fp32", *overrides)


def _export(cfg) -> int:
    return run_command("lumenseg-export", run_export, cfg)


@pytest.mark.slow
def test_cli_exports_and_fails_cleanly(toy_runs, tmp_path, capsys):
    out = tmp_path / "m"
    assert _export(_cfg([f"run={toy_runs['sf']}", f"out={out}",
                            f"runs_dir={tmp_path}"])) == 0
    assert (out / "manifest.json").is_file() and (out / "model.onnx").is_file()
    assert _export(_cfg([f"run={tmp_path / 'none'}", f"out={tmp_path / 'n'}"])) == 2
    assert "no such checkpoint" in capsys.readouterr().err
    assert _export(_cfg([f"out={tmp_path / 'n'}"])) == 2
    assert _export(_cfg([f"run={toy_runs['runs']}", "kind=mf", f"runs_dir={tmp_path}",
                            "name=x"])) == 0
    # an experiment folder + kind exports inside that folder, whatever name= says
    assert (Path(toy_runs["runs"]) / "export" / "mf" / "manifest.json").is_file()
    assert not (tmp_path / "x" / "export").exists()


def test_default_out_of_an_experiment_folder_is_inside_it(tmp_path):
    from omegaconf import OmegaConf

    from lumenseg.export.task import resolve_out

    exp = tmp_path / "runs" / "exp1"
    (exp / "sf" / "final").mkdir(parents=True)
    cfg = OmegaConf.create({"out": None, "run": str(exp), "kind": "sf", "checkpoints": None,
                            "runs_dir": str(tmp_path / "elsewhere"), "name": "default"})
    assert resolve_out(cfg) == exp / "export" / "sf"
    (exp / "sf" / "final" / "checkpoint_final.pt").write_bytes(b"")
    cfg.run = str(exp / "sf" / "final")
    assert resolve_out(cfg) == exp / "sf" / "final" / "export"
