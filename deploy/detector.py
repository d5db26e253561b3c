"""LumenDetector: camera frame (BGR uint8) -> lumen mask and centre (onnxruntime or OpenVINO)."""

from __future__ import annotations

import os
import time
from collections.abc import Callable

import cv2
import numpy as np

from deploy import backends, sessions
from deploy.center import CenterFilter, mask_center, remove_small_components
from deploy.decision import Decision, DecisionRule, decide, decide_stats, is_uniform
from deploy.fov.detect import no_tissue
from deploy.fov.tracker import make_fov_tracker
from deploy.manifest import ManifestError, check_io, check_metadata, load_model_manifest
from deploy.preprocess import check_frame, preprocess_frame_into, probability_mask
from deploy.reference import resolve_model_path
from deploy.window import FrameWindow


class Detection:
    """One detection. Pixels are camera pixels (x right, y down); never NaN.

    found: a lumen was segmented and passed deploy.decision's rule; center: filtered centre
    (moving average) or None; raw_center: this frame's centre or None (None when not found);
    mask: uint8 {0,1} HxW (camera size, also when rejected); area: mask fraction of the image in
    [0, 1]; latency_s: wall time of update() in s; reason: "ok" or why no lumen
    (deploy.decision.REASONS: "no_fov", "uniform", "empty", "too_large", "non_finite",
    "low_confidence").

    ``mask`` may be given as a zero-argument function: it is then computed on first access
    (LumenDetector's network-resolution path builds the camera-size mask only when a caller
    reads it; ``latency_s`` does not include that) and kept. Read-only after construction.
    """

    __slots__ = ("found", "center", "raw_center", "_mask", "area", "latency_s", "reason")

    def __init__(self, found: bool, center: tuple[float, float] | None,
                 raw_center: tuple[float, float] | None,
                 mask: np.ndarray | Callable[[], np.ndarray] | None, area: float,
                 latency_s: float, reason: str = "ok") -> None:
        for k, v in (("found", found), ("center", center), ("raw_center", raw_center),
                     ("_mask", mask), ("area", area), ("latency_s", latency_s),
                     ("reason", reason)):
            object.__setattr__(self, k, v)

    @property
    def mask(self) -> np.ndarray | None:
        m = self._mask
        if callable(m):
            m = m()
            object.__setattr__(self, "_mask", m)
        return m

    @property
    def mask_computed(self) -> bool:
        """False while the mask is still a pending (lazy) computation."""
        return not callable(self._mask)

    def __setattr__(self, name: str, value) -> None:
        raise AttributeError(f"Detection is read-only (cannot set {name!r})")

    def __reduce__(self):  # pickle / copy: the mask computed, the fields as given
        return (Detection, (self.found, self.center, self.raw_center, self.mask, self.area,
                            self.latency_s, self.reason))

    def __eq__(self, other) -> bool:
        if not isinstance(other, Detection):
            return NotImplemented
        same_mask = (self.mask is other.mask) or (
            self.mask is not None and other.mask is not None
            and np.array_equal(self.mask, other.mask))
        return same_mask and all(getattr(self, k) == getattr(other, k) for k in (
            "found", "center", "raw_center", "area", "latency_s", "reason"))

    __hash__ = None  # mutable-looking contents (a mask array): not hashable, like the dataclass

    def __repr__(self) -> str:
        m = "lazy" if callable(self._mask) else getattr(self._mask, "shape", None)
        return (f"Detection(found={self.found}, center={self.center}, raw_center="
                f"{self.raw_center}, mask={m}, area={self.area:.4g}, latency_s="
                f"{self.latency_s:.4g}, reason={self.reason!r})")


POSTPROCESS = ("camera", "network")  # LumenDetector(postprocess=...)
# LumenDetector(tta=...): the extra views (flipped axes of the [N, T, 3, H, W] window) whose
# flipped-back probabilities are averaged with the plain one (benchmarks/flip_tta.py)
TTA_FLIPS: dict[str, tuple[tuple[int, ...], ...]] = {
    "none": (), "hflip": ((-1,),), "hvflip": ((-1,), (-2,), (-1, -2))}


class LumenDetector:
    """Finds the lumen centre in camera frames with an exported model folder (model.onnx +
    manifest.json).

    threads: onnxruntime intra-op threads (None -> 1, leaving a core to the controller);
    threshold: probability threshold (None -> the manifest's); min_area: drop mask components
    smaller than this fraction of the image (0 = keep all); window/method: centre smoothing over
    the last ``window`` found centres ("mean" as in the paper, or "median"); decision: the
    "no lumen" rule (deploy.decision.DecisionRule or a mapping of its keys; None = defaults);
    fov: the field of view, outside which nothing is lumen ("auto": detected per video, see
    deploy.fov; a camera config entry {"kind": "circle"|"octagon", "cx", "cy", "r"}; None: off).
    ``model_path`` may be ``"reference"`` (the shipped model under models/reference/).
    backend: auto | onnxruntime | openvino; precision: auto | fp32 | bf16 | int8 (see
    deploy.backends). Only runtimes whose parity check passed at export (the manifest's
    ``checks``) are used; ``auto`` takes the fastest of them this machine runs, falling back
    (logged on the ``deploy`` logger) when one fails to load. ``runtime`` says which was picked,
    ``runtime_label`` also how it runs (threads, ensemble members, post-processing).
    members: auto | parallel | graph: with OpenVINO and ``threads`` >= 2, run an ensemble's two
    members concurrently, one core each (parallel; auto, measured faster), or the one graph with
    ``threads`` intra-op threads (graph; auto with one thread); see
    deploy.backends.OpenVinoSession.
    postprocess: where the probability map becomes a mask, a decision and a centre.
    "camera" (default): resized to the camera size once (INTER_LINEAR, into a reused buffer),
    thresholded, small components removed, the FOV applied, deploy.decision's rule from
    OpenCV's sums and the centre from the moments: the same mask and centre as the original
    path, about 3x cheaper. "network": all of it at network resolution (the FOV shrunk to it),
    the centre mapped to camera pixels, and the camera-size mask computed only when
    ``Detection.mask`` is read; cheaper still, but the rule's mean probabilities are then taken
    over network pixels, which accepts more pixel-noise maps than the camera path (see
    docs/export-deploy.md). (The original path, for speed ratios and parity tests:
    benchmarks/legacy_detector.py.)
    tta: none | hflip | hvflip: flip test-time augmentation (ours, not the paper's): the network
    also sees the window flipped left-right (hflip) or in all four flips (hvflip), and the
    flipped-back probabilities are averaged before the threshold, at 2x / 4x the inference.
    The shipped reference model gains 0.006-0.009 median DSC with hvflip on unseen synthetic
    cases, but loses a lumen in the image corner that the plain model finds (one of 10
    centring trials; docs/results/detector.md).
    """

    def __init__(self, model_path: str | os.PathLike, threads: int | None = None,
                 threshold: float | None = None, min_area: float = 0.0, window: int = 4,
                 method: str = "mean", providers: list[str] | None = None,
                 decision: DecisionRule | dict | None = None,
                 fov: str | dict | None = "auto",
                 backend: str = "auto", precision: str = "auto", members: str = "auto",
                 postprocess: str = "camera", tta: str = "none") -> None:
        if tta not in TTA_FLIPS:
            raise ValueError(f"LumenDetector: tta={tta!r}, expected one of {', '.join(TTA_FLIPS)}")
        self.tta, self._tta_flips = tta, TTA_FLIPS[tta]
        if postprocess not in POSTPROCESS:
            raise ValueError(f"LumenDetector: postprocess={postprocess!r}, expected one of "
                             f"{', '.join(POSTPROCESS)}")
        if members not in sessions.MEMBER_MODES:
            raise ValueError(f"LumenDetector: members={members!r}, expected one of "
                             f"{', '.join(sessions.MEMBER_MODES)}")
        self.postprocess, self.members = postprocess, members
        self.rule = decision if isinstance(decision, DecisionRule) else DecisionRule.from_dict(decision)
        self.onnx_path, self.manifest = load_model_manifest(resolve_model_path(model_path))
        m = self.manifest
        self.threads = 1 if threads is None else int(threads)
        if self.threads < 1:
            raise ValueError(f"LumenDetector: threads = {threads}, expected >= 1")
        self.session, self.choice = self._open(backend, precision, providers)
        self.T = m["T"]
        self.size = (m["height"], m["width"])
        self.threshold = float(m["threshold"] if threshold is None else threshold)
        if not 0.0 < self.threshold < 1.0:
            raise ValueError(f"LumenDetector: threshold {self.threshold}, expected in (0, 1)")
        if not 0.0 <= min_area < 1.0:
            raise ValueError(f"LumenDetector: min_area {min_area}, expected a fraction in [0, 1)")
        self.min_area = float(min_area)
        self._window = FrameWindow(self.T, (3, *self.size))
        self._filter = CenterFilter(window, method)
        self._fov = make_fov_tracker(fov)
        self._scratch = np.empty((*self.size, 3), np.uint8)  # the resized camera frame
        self._fov_src: np.ndarray | None = None  # camera-size FOV whose network-size copy is
        self._fov_net: np.ndarray | None = None  # cached here
        self._prob_cam: np.ndarray | None = None  # the probability at camera size (reused)
        self._warm_up()

    def _open(self, backend: str, precision: str,
              providers: list[str] | None) -> tuple[sessions.Session, backends.Choice]:
        """The session of the fastest usable runtime (see deploy.backends), checked against the
        manifest (sha256 of a variant file, graph inputs/outputs, ONNX metadata)."""
        m, folder = self.manifest, self.onnx_path.parent
        rows = backends.candidates(m, folder, backend, precision)
        checks = backends.manifest_checks(m)
        errors = []
        for k, path, _ in rows:
            b, p = k.split("/")
            where = str(path)
            try:
                backends.verify_file(path, checks[k], str(self.onnx_path.parent))
                s = backends.open_session(path, b, p, self.threads, providers, self.members)
                check_io(s.inputs(), s.outputs(), m, where)
                check_metadata(s.metadata(), dict(m, precision=checks[k].get(
                    "file_precision", m["precision"])), where)
            except ManifestError as e:
                if backend != "auto" and precision != "auto" or len(rows) == 1:
                    raise
                errors.append(f"{k}: {e}")
                backends.log.warning("LumenDetector: %s unusable (%s); trying the next", k, e)
                continue
            auto = "auto" in (backend, precision)
            why = (f"fastest passed runtime here (backend={backend}, precision={precision})"
                   if auto else "requested") + (f"; skipped {errors}" if errors else "")
            backends.log.info("LumenDetector: %s (%s)", k, why)
            return s, backends.Choice(b, p, path, why)
        raise ManifestError(f"{folder}: no runtime could be opened: {errors}")

    @property
    def runtime(self) -> str:
        """The runtime in use, 'backend/precision' (e.g. 'openvino/bf16')."""
        return self.choice.name

    @property
    def runtime_label(self) -> str:
        """One token-like line for logs and telemetry, e.g. 'openvino/int8 threads=2
        members=parallel post=network'."""
        par = "parallel" if getattr(self.session, "parallel", False) else "graph"
        return (f"{self.runtime} threads={self.threads} members={par} post={self.postprocess}"
                + (f" tta={self.tta}" if self._tta_flips else ""))

    def _warm_up(self) -> None:
        x = np.zeros((1, self.T, 3, *self.size), dtype=np.float32)
        for _ in range(2):
            self.session.run(x)

    def reset(self) -> None:
        """Forget the frame window and the centre history (e.g. at the start of a new video)."""
        self._window.reset()
        self._filter.reset()
        self._fov.reset()

    def predict(self, window: np.ndarray) -> np.ndarray:
        """Run the network on a float32 [N, T, 3, H, W] window -> probabilities [N, 1, H, W]
        (averaged over the ``tta`` flips)."""
        p = self.session.run(window)
        if not self._tta_flips:
            return p
        acc = np.array(p, dtype=np.float32, copy=True)  # the session may reuse its output
        for axes in self._tta_flips:
            acc += np.flip(self.session.run(np.ascontiguousarray(np.flip(window, axes))), axes)
        acc *= np.float32(1.0 / (1 + len(self._tta_flips)))
        return acc

    def update(self, frame_bgr: np.ndarray) -> Detection:
        """Push one camera frame (BGR uint8 HxWx3, any size) and detect the lumen in it."""
        t0 = time.perf_counter()
        try:
            check_frame(frame_bgr, "LumenDetector.update frame")
        except ValueError as e:
            raise ValueError(f"{e} (OpenCV BGR uint8 image expected)") from None
        frame_bgr = np.ascontiguousarray(frame_bgr)  # e.g. an RGB->BGR [..., ::-1] view
        h, w = frame_bgr.shape[:2]
        x = self._window.push_with(
            lambda out: preprocess_frame_into(frame_bgr, self.size, out, self._scratch))
        fov = self._fov.current(frame_bgr)  # camera size, None = the whole frame
        blank = self._nothing_to_see(frame_bgr, fov)
        if blank:  # rule 0: no tissue / uniform, the network is not asked
            self._filter.update(None)
            return Detection(found=False, center=None, raw_center=None,
                             mask=lambda: np.zeros((h, w), np.uint8), area=0.0,
                             latency_s=time.perf_counter() - t0, reason=blank)
        prob = self.predict(x)[0, 0]
        if self.postprocess == "camera":
            mask, dec = self._post_camera(prob, fov, (h, w))
            raw = mask_center(mask, values01=True) if dec.found else None
        else:
            mask_net, dec = self._post_network(prob, fov)
            raw = mask_center(mask_net, values01=True) if dec.found else None
            if raw is not None:  # network px -> camera px (the resize's pixel-centre convention)
                hn, wn = prob.shape
                raw = ((raw[0] + 0.5) * w / wn - 0.5, (raw[1] + 0.5) * h / hn - 0.5)
            thr, min_area = self.threshold, self.min_area

            def mask() -> np.ndarray:  # computed when Detection.mask is read
                return _camera_mask(prob, fov, (h, w), thr, min_area)
        center = self._filter.update(raw)
        return Detection(found=raw is not None, center=center, raw_center=raw, mask=mask,
                         area=dec.area, latency_s=time.perf_counter() - t0,
                         reason=dec.reason if raw is not None or not dec.found else "empty")

    def _nothing_to_see(self, frame_bgr: np.ndarray, fov: np.ndarray | None) -> str:
        """deploy.decision rule 0 on the camera frame: "no_fov" when it shows no tissue (an
        empty field of view, or nothing inside it above the border's lit level, see
        deploy.fov.detect.no_tissue), "uniform" when it has no contrast inside the FOV (or, with an
        empty FOV, at all), else ""."""
        empty = fov is not None and not fov.any()
        mean, std = cv2.meanStdDev(frame_bgr, mask=None if fov is None or empty
                                   else fov.astype(np.uint8))
        if is_uniform(std.ravel(), self.rule):
            return "uniform"
        if empty or no_tissue(frame_bgr, fov, self._fov.lit, mean.ravel()):
            return "no_fov"
        return ""

    def _post_camera(self, prob: np.ndarray, fov: np.ndarray | None,
                     hw: tuple[int, int]) -> tuple[np.ndarray, Decision]:
        """The original path's mask and decision (probability resized to the camera, threshold,
        small components, FOV, deploy.decision's rule) with OpenCV's sums and one resize into a
        reused buffer."""
        h, w = hw
        if not np.isfinite(prob).all():
            return np.zeros((h, w), np.uint8), Decision(False, "non_finite", 0.0, 0.0, 0.0)
        if prob.shape != (h, w):
            if self._prob_cam is None or self._prob_cam.shape != (h, w):
                self._prob_cam = np.empty((h, w), np.float32)
            prob = cv2.resize(prob, (w, h), dst=self._prob_cam, interpolation=cv2.INTER_LINEAR)
        mask = np.greater_equal(prob, np.float32(self.threshold)).view(np.uint8)
        if self.min_area > 0.0:
            mask = remove_small_components(mask, int(round(self.min_area * h * w)))
        if fov is not None:
            np.bitwise_and(mask, fov, out=mask)
        n = cv2.countNonZero(mask)
        if n == 0 or n == mask.size:
            inside = float(cv2.mean(prob)[0]) if n else 0.0
            return mask, decide_stats(n, mask.size, inside, 0.0, self.rule)
        inside = float(cv2.mean(prob, mask)[0])
        outside = (float(cv2.sumElems(prob)[0]) - inside * n) / (mask.size - n)
        return mask, decide_stats(n, mask.size, inside, outside, self.rule)

    def _post_network(self, prob: np.ndarray,
                      fov: np.ndarray | None) -> tuple[np.ndarray, Decision]:
        """Mask and decision at network resolution (the FOV shrunk to it)."""
        hn, wn = prob.shape
        if not np.isfinite(prob).all():
            return np.zeros((hn, wn), np.uint8), Decision(False, "non_finite", 0.0, 0.0, 0.0)
        mask = (prob >= self.threshold).view(np.uint8)
        if self.min_area > 0.0:
            mask = remove_small_components(mask, int(round(self.min_area * hn * wn)))
        fov_net = self._fov_at(fov, (hn, wn))
        if fov_net is not None:
            mask = mask & fov_net
        return mask, decide(mask, prob, self.rule)

    def _fov_at(self, fov: np.ndarray | None, size: tuple[int, int]) -> np.ndarray | None:
        """The camera-size FOV at network size (INTER_AREA: a pixel mostly inside is inside),
        recomputed only when the tracker's estimate changes."""
        if fov is None:
            return None
        if fov is not self._fov_src or self._fov_net is None or self._fov_net.shape != size:
            self._fov_src = fov
            self._fov_net = cv2.resize(fov.astype(np.uint8), size[::-1],
                                       interpolation=cv2.INTER_AREA)
        return self._fov_net


def _camera_mask(prob: np.ndarray, fov: np.ndarray | None, hw: tuple[int, int], threshold: float,
                 min_area: float) -> np.ndarray:
    """The camera-size mask of the "camera" path from the network-size probability map: resized
    (INTER_LINEAR), thresholded, small components removed, outside the FOV cleared."""
    h, w = hw
    if not np.isfinite(prob).all():
        return np.zeros((h, w), dtype=np.uint8)
    mask = probability_mask(prob, (h, w), threshold)
    if min_area > 0.0:
        mask = remove_small_components(mask, int(round(min_area * h * w)))
    return mask if fov is None else (mask & fov).astype(np.uint8)
