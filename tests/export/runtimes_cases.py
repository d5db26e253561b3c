"""Cases run by test_export_runtimes.py in a separate process: every runtime (backend/precision)
parity-checked at export and recorded in the manifest; the detector uses only passed ones, picks
the fastest with auto, and refuses the rest clearly."""

from __future__ import annotations

import json
import logging

import numpy as np
import pytest

import deploy.backends as backends
import deploy.runtime_support as runtime_support
import deploy.sessions as sessions
from deploy import LumenDetector
from deploy.manifest import ManifestError, load_model_manifest
from deploy.runtime_support import BackendError
from lumenseg.export.export import export_model

HAVE_OV = runtime_support.openvino_status()[0]
needs_ov = pytest.mark.skipif(not HAVE_OV, reason="openvino not installed (pip install .[fast])")
FRAME = np.zeros((32, 32, 3), np.uint8)


@pytest.fixture(scope="module")
def exported(toy_runs, tmp_path_factory):
    """The toy ensemble exported with every runtime checked."""
    out = tmp_path_factory.mktemp("rt") / "ens"
    rep = export_model(toy_runs["runs"], out, {"kind": "ensemble", "runtimes": "auto",
                                               "reduced": {"latency_repeats": 3}})
    return out, rep


def _rewrite(folder, fn):
    p = folder / "manifest.json"
    m = json.loads(p.read_text())
    fn(m)
    p.write_text(json.dumps(m))


def test_manifest_records_every_runtime(exported):
    out, rep = exported
    _, m = load_model_manifest(out)
    checks = m["checks"]
    assert set(checks) == set(backends.PREFERENCE) - {"onnxruntime/fp16"}
    fp32 = checks["onnxruntime/fp32"]
    assert fp32["passed"] and fp32["max_abs_diff"] <= 1e-4 and fp32["model"] == "model.onnx"
    assert fp32["latency_s"] > 0 and fp32["frames"] > 0
    for k, c in checks.items():
        if c["ran"]:
            assert 0 <= c["mask_agreement"] <= 1 and np.isfinite(c["dsc_change"]), k
            assert c["passed"] == (c["mask_agreement"] >= 0.999
                                   and (k.endswith("fp32") or c["dsc_change"] >= -0.02)
                                   and c["max_abs_diff"] <= (1e-4 if k.endswith("fp32")
                                                             else np.inf)), k
    assert checks["onnxruntime/int8"]["model"] in ("int8/model.onnx", "int8_nncf/model.onnx")
    if HAVE_OV:
        assert checks["openvino/fp32"]["ran"] and checks["openvino/fp32"]["passed"]
    else:
        assert not checks["openvino/fp32"]["ran"] and "openvino" in checks["openvino/fp32"]["reason"]


def test_auto_picks_the_fastest_passed_runtime(exported, caplog):
    out, _ = exported
    _, m = load_model_manifest(out)
    ok = {k: c["latency_s"] for k, c in m["checks"].items() if c["passed"]}
    with caplog.at_level(logging.INFO, logger="deploy"):
        det = LumenDetector(out)
    assert det.runtime == min(ok, key=ok.get)
    assert det.runtime in caplog.text
    d = det.update(FRAME)
    assert d.mask.shape == (32, 32)
    # an explicit, passed runtime is used as asked
    det = LumenDetector(out, backend="onnxruntime", precision="fp32")
    assert det.runtime == "onnxruntime/fp32" and det.choice.reason == "requested"


@needs_ov
def test_openvino_fp32_matches_onnxruntime(exported):
    out, _ = exported
    x = np.random.default_rng(0).random((2, 3, 3, 32, 32), dtype=np.float32)
    a = LumenDetector(out, backend="onnxruntime", precision="fp32").predict(x)
    b = LumenDetector(out, backend="openvino", precision="fp32").predict(x)
    assert b.shape == (2, 1, 32, 32) and np.abs(a - b).max() < 1e-4


def test_failed_or_missing_check_is_refused(exported, tmp_path, monkeypatch):
    import shutil

    # the parity refusal must hold on any CPU: claim bf16 runs here (a CPU without native bf16
    # would refuse openvino/bf16 for that reason first, before reading its check)
    if HAVE_OV:
        here = dict(runtime_support.machine_runtimes(), **{"openvino/bf16": ""})
        monkeypatch.setattr(backends, "machine_runtimes", lambda: here)
    out = tmp_path / "copy"
    shutil.copytree(exported[0], out)

    def fail_bf16(m):
        m["checks"]["openvino/bf16"].update(passed=False, ran=True, mask_agreement=0.9,
                                            dsc_change=-0.1)
        del m["checks"]["openvino/int8"]
    _rewrite(out, fail_bf16)
    if HAVE_OV:
        with pytest.raises(BackendError, match=r"openvino/bf16: parity check failed "
                                               r"\(mask_agreement 0.9"):
            LumenDetector(out, precision="bf16")
        with pytest.raises(BackendError, match="no parity check in the manifest"):
            LumenDetector(out, backend="openvino", precision="int8")
    assert LumenDetector(out).runtime not in ("openvino/bf16", "openvino/int8")
    with pytest.raises(BackendError, match="expected auto, onnxruntime, openvino"):
        LumenDetector(out, backend="tensorrt")
    with pytest.raises(BackendError, match="expected auto, fp32, bf16, int8"):
        LumenDetector(out, precision="int4")


def test_runtime_this_machine_cannot_run(exported, monkeypatch, caplog):
    out, _ = exported
    real = runtime_support.machine_runtimes()
    fake = {k: ("openvino is not installed (test)" if k.startswith("openvino") else v)
            for k, v in real.items()}
    monkeypatch.setattr(backends, "machine_runtimes", lambda: fake)
    with pytest.raises(BackendError, match=r"openvino/bf16: openvino is not installed.*runnable "
                                           r"here: onnxruntime/fp32"):
        LumenDetector(out, backend="openvino", precision="bf16")
    assert LumenDetector(out).runtime.startswith("onnxruntime/")


def test_corrupted_variant_falls_back_with_auto(exported, tmp_path, caplog):
    import shutil

    out = tmp_path / "copy"
    shutil.copytree(exported[0], out)
    _rewrite(out, lambda m: m["checks"]["onnxruntime/int8"].update(passed=True, latency_s=1e-9))
    _, m = load_model_manifest(out)
    assert LumenDetector(out).runtime == "onnxruntime/int8"  # now the "fastest"
    bad = m["checks"]["onnxruntime/int8"]["model"]
    with open(out / bad, "ab") as f:
        f.write(b"x")
    with caplog.at_level(logging.WARNING, logger="deploy"):
        det = LumenDetector(out)
    assert m["checks"][det.runtime]["model"] != bad
    assert "onnxruntime/int8 unusable" in caplog.text and "sha256" in caplog.text
    with pytest.raises(ManifestError, match="sha256"):
        LumenDetector(out, backend="onnxruntime", precision="int8")


def test_older_manifest_without_checks_allows_onnxruntime_fp32_only(exported, tmp_path):
    import shutil

    out = tmp_path / "old"
    shutil.copytree(exported[0], out)
    _rewrite(out, lambda m: m.pop("checks"))
    assert LumenDetector(out).runtime == "onnxruntime/fp32"
    with pytest.raises(BackendError, match="no parity check"):
        LumenDetector(out, backend="openvino", precision="fp32")


@needs_ov
def test_openvino_ensemble_members_in_parallel_match_the_graph(exported):
    """threads=2, members=parallel (and auto, the default): the ensemble's two members run
    concurrently, with the same probabilities as the one graph (members=graph, and one thread,
    keep the graph). A graph whose tail is not
    sigmoid(c * (a + b)) (onnxruntime's QDQ file quantises the sigmoid's input and output) runs
    as one graph."""
    import openvino as ov

    out, _ = exported
    _, m = load_model_manifest(out)
    x = np.random.default_rng(0).random((2, 3, 3, 32, 32), dtype=np.float32)
    ran = []
    for k, c in m["checks"].items():
        b, p = k.split("/")
        if b != "openvino" or not c.get("passed"):
            continue
        graph = LumenDetector(out, threads=2, backend=b, precision=p, members="graph")
        auto = LumenDetector(out, threads=2, backend=b, precision=p)  # members=auto
        split = sessions.ensemble_split(ov.Core().read_model(str(out / c["model"])))
        if split is None:
            with pytest.raises(BackendError, match="members=parallel needs an ensemble graph"):
                LumenDetector(out, threads=2, backend=b, precision=p, members="parallel")
            assert "members=graph" in graph.runtime_label and not auto.session.parallel
            continue
        par = LumenDetector(out, threads=2, backend=b, precision=p, members="parallel")
        assert par.session.parallel and not graph.session.parallel, k
        assert auto.session.parallel, k  # auto: the members in parallel with 2+ threads
        assert "members=parallel" in par.runtime_label and "in parallel" in par.session.layout
        pa, pg = par.predict(x), graph.predict(x)
        assert pa.shape == pg.shape == (2, 1, 32, 32)
        assert np.abs(pa - pg).max() <= (1e-5 if p != "bf16" else 0.05), k
        assert ((pa >= 0.5) == (pg >= 0.5)).mean() >= 0.999, k
        f = np.full((48, 64, 3), 90, np.uint8)
        assert par.update(f).reason == graph.update(f).reason
        ran.append(k)
    assert "openvino/fp32" in ran, ran
    one = LumenDetector(out, threads=1, backend="openvino", precision="fp32")
    assert not one.session.parallel and "members=graph" in one.runtime_label


@needs_ov
def test_members_parallel_needs_an_ensemble_graph(tmp_path):
    import onnx
    from onnx import TensorProto, helper

    g = helper.make_graph([helper.make_node("Sigmoid", ["x"], ["y"])], "not_ensemble",
                          [helper.make_tensor_value_info("x", TensorProto.FLOAT, [1, 3, 3, 8, 8])],
                          [helper.make_tensor_value_info("y", TensorProto.FLOAT, [1, 3, 3, 8, 8])])
    path = tmp_path / "m.onnx"
    onnx.save(helper.make_model(g, opset_imports=[helper.make_opsetid("", 18)]), str(path))
    assert not sessions.OpenVinoSession(path, threads=2, members="auto").parallel
    with pytest.raises(BackendError, match="members=parallel needs an ensemble graph"):
        sessions.OpenVinoSession(path, threads=2, members="parallel")
