"""Compiled models behind one interface (``Session.run``): an onnxruntime CPU session and an
OpenVINO CPU model (whole graph, or an ensemble's two members as two concurrent requests).
Which runtime to open, and the check against the manifest, are deploy.backends'.
Torch-free; OpenVINO is imported only when used.
"""

from __future__ import annotations

import threading
import weakref
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from deploy.manifest import ManifestError
from deploy.runtime_support import BackendError, available_here, key, openvino_status

MEMBER_MODES = ("auto", "parallel", "graph")  # how an ensemble runs with 2+ threads (OpenVINO)


@dataclass
class IOArg:
    """name / shape / type of a graph input or output, like onnxruntime's NodeArg."""

    name: str
    shape: list
    type: str


class Session:
    """One compiled model: ``run(x [N, T, 3, H, W] float32) -> prob [N, 1, H, W] float32``."""

    backend: str = ""
    precision: str = ""
    layout: str = ""  # how it runs, e.g. "one graph, 2 thread(s)" (logs and telemetry)

    def __init__(self, path: Path) -> None:
        self.path = Path(path)

    def inputs(self) -> list[IOArg]:
        raise NotImplementedError

    def outputs(self) -> list[IOArg]:
        raise NotImplementedError

    def metadata(self) -> dict[str, str]:
        """The ONNX metadata_props the runtime exposes (may be empty)."""
        return {}

    def run(self, x: np.ndarray) -> np.ndarray:
        raise NotImplementedError

    @property
    def name(self) -> str:
        return key(self.backend, self.precision)


def make_session(onnx_path: str | Path, threads: int = 1, providers: list[str] | None = None):
    """An onnxruntime InferenceSession with pinned threads, spinning off and full graph
    optimisation; a model onnxruntime cannot load is a ManifestError naming the file."""
    import onnxruntime as ort

    so = ort.SessionOptions()
    so.intra_op_num_threads = int(threads)
    so.inter_op_num_threads = 1
    so.execution_mode = ort.ExecutionMode.ORT_SEQUENTIAL
    so.graph_optimization_level = ort.GraphOptimizationLevel.ORT_ENABLE_ALL
    so.add_session_config_entry("session.intra_op.allow_spinning", "0")
    so.add_session_config_entry("session.inter_op.allow_spinning", "0")
    so.log_severity_level = 3
    try:
        return ort.InferenceSession(str(onnx_path), sess_options=so,
                                    providers=providers or ["CPUExecutionProvider"])
    except Exception as e:  # onnxruntime raises its own exception types
        raise ManifestError(f"{onnx_path}: onnxruntime cannot load the model: {e}") from e


class OrtSession(Session):
    """onnxruntime CPU session (pinned threads, spinning off, full graph optimisation)."""

    backend = "onnxruntime"

    def __init__(self, path: Path, threads: int = 1, precision: str = "fp32",
                 providers: list[str] | None = None) -> None:
        super().__init__(path)
        self.precision = precision
        self.session = make_session(path, threads, providers)
        self.layout = f"one graph, {int(threads)} thread(s)"
        self._in = self.session.get_inputs()[0].name
        self._out = self.session.get_outputs()[0].name

    def inputs(self) -> list[IOArg]:
        return [IOArg(a.name, list(a.shape), a.type) for a in self.session.get_inputs()]

    def outputs(self) -> list[IOArg]:
        return [IOArg(a.name, list(a.shape), a.type) for a in self.session.get_outputs()]

    def metadata(self) -> dict[str, str]:
        return dict(self.session.get_modelmeta().custom_metadata_map)

    def run(self, x: np.ndarray) -> np.ndarray:
        return self.session.run([self._out], {self._in: x})[0]


class OpenVinoSession(Session):
    """OpenVINO CPU model compiled for batch 1 (latency hint, one stream, no core pinning: the
    core is shared with the controller); larger batches run frame by frame.

    precision: fp32 -> INFERENCE_PRECISION_HINT f32; bf16 -> bf16; int8 (a QDQ file) -> f32
    for the layers left unquantised (faster than bf16 there in our benchmark, and closer).

    members: how an ensemble graph (``sigmoid(c * (a + b))``, ensemble_split below)
    runs with ``threads`` >= 2. ``"parallel"``: the two members are compiled as two models of
    ``threads // 2`` threads each; the calling thread runs SF while a helper thread runs MF
    (OpenVINO releases the GIL; two ``start_async`` requests ran one after the other, measured),
    the mean and the sigmoid in numpy; ``"graph"``: the whole graph with ``threads`` intra-op
    threads; ``"auto"``: parallel for an ensemble graph with ``threads`` >= 2, else the graph
    (2026-12-14, quiet 2-core machine, 2 threads, 128 px NNCF INT8: update p50 6.4 ms as one
    graph, 5.3 ms with the helper thread; 2026-12-20: see docs/results/speed.md).
    """

    backend = "openvino"

    def __init__(self, path: Path, threads: int = 1, precision: str = "fp32",
                 members: str = "auto") -> None:
        super().__init__(path)
        ok, why = openvino_status()
        if not ok:
            raise BackendError(f"backend openvino: {why}; available here: "
                               f"{', '.join(available_here())}")
        if members not in MEMBER_MODES:
            raise BackendError(f"members={members!r}: expected one of {', '.join(MEMBER_MODES)}")
        import openvino as ov

        self.precision = precision
        core = ov.Core()
        try:
            model = core.read_model(str(path))
        except Exception as e:  # OpenVINO raises RuntimeError subclasses
            raise ManifestError(f"{path}: OpenVINO cannot read the model: {e}") from e
        self._meta = _ov_metadata(model)
        self._inputs = [_ov_arg(p, "tensor(float)") for p in model.inputs]
        self._outputs = [_ov_arg(p, "tensor(float)") for p in model.outputs]
        if len(model.inputs) == 1:
            shape = [1, *[d.get_length() for d in list(model.inputs[0].get_partial_shape())[1:]]]
            model.reshape({model.inputs[0].get_any_name(): shape})
        split = ensemble_split(model)
        if members == "parallel" and split is None:
            raise BackendError(f"{path}: members=parallel needs an ensemble graph "
                               "(sigmoid(c * (a + b))); this one is not")
        parallel = split is not None and (members == "parallel"
                                          or (members == "auto" and int(threads) >= 2))
        hint = "bf16" if precision == "bf16" else "f32"

        def compile_(m, n_threads):
            cfg = {"INFERENCE_PRECISION_HINT": hint, "INFERENCE_NUM_THREADS": int(n_threads),
                   "NUM_STREAMS": 1, "PERFORMANCE_HINT": "LATENCY", "ENABLE_CPU_PINNING": False}
            try:
                return core.compile_model(m, "CPU", cfg)
            except Exception as e:
                raise BackendError(f"{path}: OpenVINO cannot compile it for "
                                   f"{key('openvino', precision)}: {e}") from e

        self._members: list | None = None
        if parallel:
            ports, self._scale = split
            param = model.get_parameters()[0]
            per = max(1, int(threads) // 2)
            self._members = [compile_(ov.Model([port], [param], f"member{i}"), per)
                             .create_infer_request() for i, port in enumerate(ports)]
            self._helper = _InferThread(self._members[1])
            weakref.finalize(self, self._helper.close)
            self.layout = f"2 members in parallel, {per} thread(s) each"
        else:
            self.compiled = compile_(model, threads)
            self._request = self.compiled.create_infer_request()
            self.layout = f"one graph, {int(threads)} thread(s)"

    def inputs(self) -> list[IOArg]:
        return self._inputs

    def outputs(self) -> list[IOArg]:
        return self._outputs

    def metadata(self) -> dict[str, str]:
        return self._meta

    @property
    def parallel(self) -> bool:
        """True when the ensemble's members run as two concurrent requests."""
        return self._members is not None

    def _run_one(self, x1: np.ndarray) -> np.ndarray:
        if self._members is None:
            self._request.infer({0: x1}, share_inputs=True)
            return np.array(self._request.get_output_tensor(0).data, copy=True)
        self._helper.start(x1)  # MF on the helper thread, SF here: one core each
        try:
            self._members[0].infer({0: x1}, share_inputs=True)
        finally:
            self._helper.wait()
        a, b = (r.get_output_tensor(0).data for r in self._members)
        z = np.add(a, b, dtype=np.float32)
        z *= np.float32(-self._scale)  # prob = sigmoid(scale * (a + b)), as the graph's tail
        with np.errstate(over="ignore"):
            np.exp(z, out=z)
        z += np.float32(1.0)
        return np.reciprocal(z, out=z)

    def run(self, x: np.ndarray) -> np.ndarray:
        x = np.ascontiguousarray(x, dtype=np.float32)
        if len(x) == 1:
            return self._run_one(x)
        outs = [self._run_one(x[i:i + 1]) for i in range(len(x))]
        return np.concatenate(outs) if outs else np.zeros((0, 1, *x.shape[-2:]), np.float32)


class _InferThread:
    """One OpenVINO infer request run on a persistent daemon thread: ``start(x)`` hands it an
    input, ``wait()`` returns when it is done and re-raises its error. Holds no reference to
    the session, so the session can be collected (its finalizer calls ``close``)."""

    def __init__(self, request) -> None:
        self._request = request
        self._go, self._done = threading.Event(), threading.Event()
        self._x = None
        self._error: BaseException | None = None
        self._closed = False
        self.thread = threading.Thread(target=self._loop, name="openvino-member", daemon=True)
        self.thread.start()

    def _loop(self) -> None:
        while True:
            self._go.wait()
            self._go.clear()
            if self._closed:
                return
            try:
                self._request.infer({0: self._x}, share_inputs=True)
                self._error = None
            except BaseException as e:  # handed to the caller's wait()
                self._error = e
            finally:
                self._done.set()

    def start(self, x: np.ndarray) -> None:
        self._x = x
        self._done.clear()
        self._go.set()

    def wait(self) -> None:
        self._done.wait()
        if self._error is not None:
            err, self._error = self._error, None
            raise err

    def close(self) -> None:
        self._closed = True
        self._go.set()


def ensemble_split(model) -> tuple[list, float] | None:
    """([member output a, member output b], c) when an OpenVINO model ends in
    ``Sigmoid(Multiply(Add(a, b), c))`` with a scalar constant ``c`` (lumenseg's ensemble:
    sigmoid of the mean of the SF and MF logits), else None."""
    try:
        if len(model.outputs) != 1 or len(model.get_parameters()) != 1:
            return None
        node = model.get_results()[0].input_value(0).get_node()
        if node.get_type_name() != "Sigmoid":
            return None
        node = node.input_value(0).get_node()
        if node.get_type_name() != "Multiply":
            return None
        scale, add = None, None
        for i in range(2):
            n = node.input_value(i).get_node()
            if n.get_type_name() == "Constant" and n.get_data().size == 1:
                scale = float(n.get_data().reshape(-1)[0])
            elif n.get_type_name() == "Add":
                add = n
        if scale is None or add is None:
            return None
        return [add.input_value(0), add.input_value(1)], scale
    except Exception:  # an unexpected graph is simply not split
        return None


def _ov_arg(port, type_name: str) -> IOArg:
    dims = [d.get_length() if d.is_static else "N" for d in port.get_partial_shape()]
    return IOArg(port.get_any_name(), dims, type_name if str(port.get_element_type()) in
                 ("<Type: 'float32'>", "f32", "float32") else str(port.get_element_type()))


def _ov_metadata(model) -> dict[str, str]:
    """The lumenseg.* ONNX metadata_props OpenVINO keeps under rt_info['framework']."""
    out: dict[str, str] = {}
    try:
        for k in model.get_rt_info()["framework"]:
            if str(k).startswith("lumenseg."):
                out[str(k)] = model.get_rt_info(["framework", str(k)]).astype(str)
    except Exception:  # metadata is a second check after the sha256
        return {}
    return out

