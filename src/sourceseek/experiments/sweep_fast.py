"""The fast closed loop for sweeps: many robots in lockstep, batched inference, region-of-interest detection.

Same loop as :func:`sourceseek.closedloop.camera.run_closed_loop` (the same controller, the same
innovation-gated, dead-reckoned measurement, the same summary), with two changes in how the
frames are perceived, each an option of the sweep (``[sweep] fast = true``, ``lockstep = B``,
``roi = true|false``):

- **lockstep** (``lockstep = B``; default 32, or fewer so that every worker gets a task): the B runs of one task are
  perceived as one batch at every camera frame (the ECA on chunks of ``ECA_CHUNK`` frames, then each
  detector on its share in one call). Runs that share the scene's controller and loop (same obstacle,
  source, gains, dt, horizon, loop settings, rate; starts, seeds, backgrounds and occlusion may differ)
  are advanced by the **vectorised driver** (:mod:`sourceseek.experiments.sweep_lockstep`, ``vector =
  true``, the default): one numpy state for the B robots, the standard loop's solver rules, frame
  sampler and measurement per robot, motion blur included. Other runs (random scenes, several obstacles)
  each run in a thread with the scalar controller, and only the inference is shared. The runs of one
  task are grouped by detector and models (the hybrid's ``eca`` option included: a shipped variant's
  name or an ``eca.onnx`` file, loaded as the standard loop loads it).
- **region of interest** (``roi = true``, the default with ``fast``): YOLOv10 (chosen by the ECA, or
  alone) runs on a crop of the network input around the loop's *predicted* position (the
  dead-reckoned estimate at that instant, the value the innovation gate compares against):
  ``roi_px = 32`` (default; 32 x 32 input px = 20 x 20 map px, its origin on the stride-8 grid, so
  the crop is centred on the prediction within 4 px) or ``roi_px = 64`` (64 x 64 input px, origin on
  the stride-32 grid: the full frame's anchor grid, the robot anywhere in the middle half). The
  frame is run at full size instead (**re-acquisition**) on the first frame, when the crop finds
  nothing, when the best box lies within 4 input px of an inner crop edge, or when a box centre is
  off the map. RT-DETR (fixed-size transformer input) always runs on the full frame. Counted per
  run: ``roi_frames``, ``roi_full_frames``.

- **in-gate score** (the loop option ``gate_score``, with ``gate_score_motion``): each run's
  :class:`~sourceseek.control.CallbackMeasurement` gets an ``in_gate_fn``, so the measurement's own code
  decides as in the standard loop; the weaker boxes of a frame are decoded again from that frame's row of the
  batch's network output, kept with the result (:func:`in_gate_frame`; a crop's output with the crop's offset,
  as its confident boxes): no second inference. Under ``harsh`` the crops keep no frame (every frame is
  re-acquired at full size), so there the boxes come from the full frame as in the standard loop.

Loop options the fast loop does not implement (:func:`_unsupported_options`: the second opinion, any option
outside :data:`FAST_OPTION_FIELDS`) send the run to the standard loop, with a ``fast.fallback`` note in its row.

The static accuracy of ROI against full-frame detection, and the closed-loop outcomes with both,
are measured in ``benchmarks/bench_sweep.py`` (results in ``benchmarks/RESULTS.md``).
"""

from __future__ import annotations

import math
import os
import threading
import time
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from .sweep_lockstep import frame_estimate, in_gate_frame, run_camera
from .sweep_spec import ROI_DEFAULT_PX

__all__ = ["RoiDetector", "LockstepPerception", "execute_fast", "int8_model", "FAST_DETECTORS"]

FAST_DETECTORS = ("yolo", "rtdetr", "hybrid")
ROI_HW = (64, 64)
ROI_ALIGN = 32
ROI_EDGE_PX = 4.0
ROI_SIZES = {32: 8, 64: 32}
"""``[sweep] roi_px``: the square crop's side in network-input px -> the grid its origin snaps to. 64 snaps to
the largest stride (32: the crop's anchor grid is the full frame's, the robot anywhere in the middle half);
32 snaps to the finest stride (8: the crop is centred on the prediction within 4 px, the anchor grid of the
stride-8 head is the full frame's). Accuracy of both beside full frame: benchmarks/bench_sweep.py."""
ECA_CHUNK = 4
"""The ECA runs on at most this many frames per onnxruntime call: its per-frame cost grows with the
batch beyond a few frames (its camera-resolution tensors leave the core's cache), unlike YOLO's."""

_CACHE: dict[tuple, Any] = {}


class RoiDetector:
    """YOLO on a crop of its network input around a predicted position (see the module docstring).

    ``det`` is a loaded :class:`~sourceseek.perception.detectors.OnnxDetector` with the dense
    (fully convolutional) head. :meth:`detect_batch` returns, per frame, a
    :class:`~sourceseek.perception.detections.DetectionResult` in map px, or None when the crop
    lost the robot (the caller re-runs the full frame)."""

    def __init__(self, det, *, crop_hw=ROI_HW, align: int = ROI_ALIGN, edge_px: float = ROI_EDGE_PX,
                 session=None):
        if det.box_format != "cxcywh_input_px_dense":
            raise ValueError(f"ROI detection needs a fully convolutional dense head, {det.kind} has {det.box_format}")
        self.det = det
        g = det.geometry
        self.g = g
        self.crop_hw = (min(int(crop_hw[0]), g.input_hw[0]), min(int(crop_hw[1]), g.input_hw[1]))
        self.align = int(align)
        pc = getattr(det, "phase_correction", None)
        if pc is not None and self.align % pc.period_input_px:
            raise ValueError(f"ROI align {self.align} px is not a multiple of the phase correction's period "
                             f"({pc.period_input_px:g} input px): the crop's stride grid would not be the full "
                             f"frame's. Fix: align = {ROI_ALIGN} (the default) or another multiple of "
                             f"{pc.period_input_px:g}")
        self.edge_px = float(edge_px)
        self.session = session  # another onnxruntime session for the crops (the int8 model), or None
        from ..perception.detectors import _resize_taps

        self._ty = _resize_taps(g.image_hw[0], g.resized_hw[0])
        self._tx = _resize_taps(g.image_hw[1], g.resized_hw[1])

    def _origin(self, center_px) -> tuple[int, int]:
        g = self.g
        sx = g.resized_hw[1] / g.image_hw[1] * g.render_scale
        sy = g.resized_hw[0] / g.image_hw[0] * g.render_scale
        u, v = center_px[0] * sx + g.pad_left, center_px[1] * sy + g.pad_top
        ch, cw = self.crop_hw
        a = self.align
        c0 = int(math.floor((u - cw / 2) / a + 0.5)) * a
        r0 = int(math.floor((v - ch / 2) / a + 0.5)) * a
        c0 = min(max(c0, 0), (g.input_hw[1] - cw) // a * a)
        r0 = min(max(r0, 0), (g.input_hw[0] - ch) // a * a)
        return r0, c0

    def _origins(self, centers_px) -> np.ndarray:
        """(B, 2) int64 crop origins (row, column) of B centres: :meth:`_origin` of each, in one numpy pass
        (the same float arithmetic; a non-finite centre goes through :meth:`_origin`, which refuses it)."""
        C = np.asarray(centers_px, dtype=np.float64).reshape(-1, 2)
        if not np.isfinite(C).all():
            return np.array([self._origin(c) for c in C], dtype=np.int64).reshape(-1, 2)
        g = self.g
        sx = g.resized_hw[1] / g.image_hw[1] * g.render_scale
        sy = g.resized_hw[0] / g.image_hw[0] * g.render_scale
        u, v = C[:, 0] * sx + g.pad_left, C[:, 1] * sy + g.pad_top
        ch, cw = self.crop_hw
        a = self.align
        c0 = np.floor((u - cw / 2) / a + 0.5).astype(np.int64) * a
        r0 = np.floor((v - ch / 2) / a + 0.5).astype(np.int64) * a
        c0 = np.clip(c0, 0, (g.input_hw[1] - cw) // a * a)
        r0 = np.clip(r0, 0, (g.input_hw[0] - ch) // a * a)
        return np.stack([r0, c0], axis=1)

    def _crop_input(self, image: np.ndarray, r0: int, c0: int) -> np.ndarray:
        """The network input's window [r0:r0+h, c0:c0+w] computed from the image directly
        (bilinear, half-pixel centres, rounded to uint8 levels, padding where the letterbox pads)."""
        from ..perception.detectors import PAD_VALUE

        g = self.g
        ch, cw = self.crop_hw
        rows = np.arange(r0, r0 + ch) - g.pad_top
        cols = np.arange(c0, c0 + cw) - g.pad_left
        rv = (rows >= 0) & (rows < g.resized_hw[0])
        cv = (cols >= 0) & (cols < g.resized_hw[1])
        rr, cc = rows[rv], cols[cv]
        y0, y1, wy = (t[rr] for t in self._ty)
        x0, x1, wx = (t[cc] for t in self._tx)
        lo, hi = int(min(x0.min(), x1.min())), int(max(x0.max(), x1.max())) + 1
        band0 = image[y0, lo:hi].astype(np.float32)  # only the rows and columns the window reads
        band1 = image[y1, lo:hi].astype(np.float32)
        a = band0 + (band1 - band0) * wy[:, None, None]
        x0, x1 = x0 - lo, x1 - lo
        b = a[:, x0] + (a[:, x1] - a[:, x0]) * wx[None, :, None]
        np.rint(b, out=b)
        if rv.all() and cv.all():
            return b
        out = np.full((ch, cw, 3), PAD_VALUE, dtype=np.float32)
        out[np.ix_(rv, cv)] = b
        return out

    def crops_batch(self, images: np.ndarray, origins: Sequence[tuple[int, int]]) -> np.ndarray:
        """The network-input windows of all frames at once, (B, h, w, 3) float32: the same taps and
        float arithmetic as :meth:`_crop_input` (which it equals exactly), gathered in one pass."""
        from ..perception.detectors import PAD_VALUE

        g = self.g
        ch, cw = self.crop_hw
        o = np.asarray(origins, dtype=np.int64).reshape(-1, 2)
        rows = o[:, :1] + np.arange(ch)[None, :] - g.pad_top  # (B, h) rows of the resized image
        cols = o[:, 1:] + np.arange(cw)[None, :] - g.pad_left
        rv = (rows >= 0) & (rows < g.resized_hw[0])
        cv = (cols >= 0) & (cols < g.resized_hw[1])
        rr = np.clip(rows, 0, g.resized_hw[0] - 1)
        cc = np.clip(cols, 0, g.resized_hw[1] - 1)
        y0, y1, wy = (t[rr] for t in self._ty)
        x0, x1, wx = (t[cc] for t in self._tx)
        B, H, W, C = images.shape
        px = images.reshape(B * H * W, C)  # the pixels as rows: one flat take per tap beats 3-d fancy indexing
        base = (np.arange(B) * (H * W))[:, None, None]
        r0, r1 = base + y0[:, :, None] * W, base + y1[:, :, None] * W
        X0, X1 = x0[:, None, :], x1[:, None, :]
        wyb = wy[:, :, None, None]
        a0 = px.take(r0 + X0, axis=0).astype(np.float32)  # (B, h, w, 3): rows y0 / y1 at columns x0 / x1
        a0 += (px.take(r1 + X0, axis=0).astype(np.float32) - a0) * wyb
        a1 = px.take(r0 + X1, axis=0).astype(np.float32)
        a1 += (px.take(r1 + X1, axis=0).astype(np.float32) - a1) * wyb
        a1 -= a0
        a1 *= wx[:, None, :, None]
        a0 += a1
        np.rint(a0, out=a0)
        if not (rv.all() and cv.all()):
            inside = rv[:, :, None] & cv[:, None, :]
            a0[~inside] = PAD_VALUE
        return a0

    def detect_batch(self, images: np.ndarray, centers_px: np.ndarray):
        """Per frame: the crop's DetectionResult (map px), or None if the robot was lost; timings ms/frame.
        Keeps the batch's network output and each crop's offset (input px, column and row) in :attr:`last_batch`."""
        from ..perception.detections import DetectionResult

        det = self.det
        b = len(images)
        t0 = time.perf_counter()
        origins = self._origins(centers_px)
        x = self.crops_batch(np.asarray(images), origins)
        x = np.ascontiguousarray(x.transpose(0, 3, 1, 2))
        x *= np.float32(1.0 / 255.0)
        t1 = time.perf_counter()
        if self.session is not None:
            out = self.session.run(None, {det._input_name: x})[0]
        else:
            out = det._run(x)
        t2 = time.perf_counter()
        ch, cw = self.crop_hw
        H, W = self.g.input_hw
        self.last_batch = (out, origins[:, ::-1])  # each crop's output and offset (column, row): the in-gate score
        decoded = det.decode_dense_batch(out, origins[:, ::-1])  # = _decode_dense of each frame
        # the best box's centre of every frame (Detections.centers_px's arithmetic) -> lost or kept, all at once
        best = [d.best() for d, _ in decoded]
        bx = np.array([d.xyxy[j] if j is not None else (np.nan,) * 4 for (d, _), j in zip(decoded, best)]).reshape(b, 4)
        u, v = self._input_center(((bx[:, 0] + bx[:, 2]) / 2.0, (bx[:, 1] + bx[:, 3]) / 2.0))
        r0, c0 = origins[:, 0], origins[:, 1]
        e = self.edge_px
        n_off = np.array([n for _, n in decoded])
        lost = (np.array([j is None for j in best]) | (n_off > 0)
                | ((c0 > 0) & (u - c0 < e)) | ((c0 + cw < W) & (c0 + cw - u < e))
                | ((r0 > 0) & (v - r0 < e)) | ((r0 + ch < H) & (r0 + ch - v < e)))
        res = []
        for (d, n), gone in zip(decoded, lost.tolist()):
            if gone:
                res.append(None)
            else:
                res.append(DetectionResult(d, {}, n))
                det._count(d, n)
        t3 = time.perf_counter()
        tm = {"pre": (t1 - t0) * 1e3 / b, "infer": (t2 - t1) * 1e3 / b, "post": (t3 - t2) * 1e3 / b}
        return res, tm

    def _input_center(self, c_px) -> tuple[float, float]:
        g = self.g
        sx = g.resized_hw[1] / g.image_hw[1] * g.render_scale
        sy = g.resized_hw[0] / g.image_hw[0] * g.render_scale
        return c_px[0] * sx + g.pad_left, c_px[1] * sy + g.pad_top


def int8_model(det, *, cache_dir: str | os.PathLike | None = None, n_calibration: int = 64) -> Path:
    """The int8 (QDQ, per-channel) twin of ``det``'s ONNX model for ROI crops, built once and cached.

    Convolutions of the backbone and neck are quantised (onnxruntime's static quantisation, MinMax
    calibration on ``n_calibration`` ROI crops rendered at seeded random positions over the four paper
    backgrounds); the detection head (``/model.23/``: box regression, DFL, scores) stays fp32, because
    quantising it too moved the box centres (RMSE 0.11 -> 0.27 px on clean grassland). Cached as
    ``<cache_dir>/<sha256 of the fp32 file>-int8.onnx`` (default ``$SOURCESEEK_CACHE`` or
    ``~/.cache/sourceseek``); needs the ``onnx`` package (``pip install onnx``, part of ``[train]``)."""
    from .sweep_spec import content_sha256

    src = Path(det.model_path)
    digest = content_sha256(src)[:16]
    cache = Path(cache_dir or os.environ.get("SOURCESEEK_CACHE") or Path.home() / ".cache" / "sourceseek")
    dest = cache / f"{digest}-int8.onnx"
    if dest.is_file():
        return dest
    try:
        import onnx
        from onnxruntime.quantization import CalibrationDataReader, QuantFormat, QuantType, quantize_static
        from onnxruntime.quantization.shape_inference import quant_pre_process
    except ImportError as exc:
        from ..errors import ConfigError

        raise ConfigError("sweep.int8", f"int8 quantisation needs the onnx package ({exc})",
                          "pip install onnx (or install sourceseek[train]), or leave int8 off") from None
    from dataclasses import replace

    from ..io import atomic_write_with
    from ..world import Camera
    from ..world.scenario import paper_scenario

    roi = RoiDetector(det)
    rng = np.random.default_rng(20261215)
    crops = []
    sc0 = paper_scenario()
    for k, bg in enumerate(("grassland", "cracked_land", "ocean1", "ocean2")):
        cam = Camera.from_scenario(replace(sc0, world=replace(sc0.world, background=bg)), scale=det.render_scale,
                                   seed=k)
        for i in range(n_calibration // 4):
            p = (rng.uniform(3, sc0.map.width - 3), rng.uniform(3, sc0.map.height - 3))
            c = roi._crop_input(cam.render(p, i), *roi._origin(p))
            crops.append((c.transpose(2, 0, 1)[None] / 255.0).astype(np.float32))

    class _Reader(CalibrationDataReader):
        def __init__(self):
            self._it = iter(crops)

        def get_next(self):
            x = next(self._it, None)
            return None if x is None else {det._input_name: x}

    cache.mkdir(parents=True, exist_ok=True)
    import tempfile

    with tempfile.TemporaryDirectory(dir=cache) as tmp:
        pre = Path(tmp) / "pre.onnx"
        quant_pre_process(str(src), str(pre), skip_symbolic_shape=True)
        head = [n.name for n in onnx.load(str(pre)).graph.node if "/model.23/" in n.name]

        def write(p: Path):
            quantize_static(str(pre), str(p), _Reader(), quant_format=QuantFormat.QDQ, per_channel=True,
                            activation_type=QuantType.QUInt8, weight_type=QuantType.QInt8, nodes_to_exclude=head)

        atomic_write_with(dest, write)
    return dest


def _estimator(kind: str, models_dir: str | None, threads: int, map_size_px, eca: str | None = None):
    """The group's estimator (cached per process, keyed also on the content of the files it loads: a model retrained
    or calibrated again in this process is loaded again): ``eca`` is the hybrid's ECA option (a shipped variant's
    name or an ``eca.onnx`` file; None: ``models_dir``'s, else the shipped one), as ``make_measurement`` loads it."""
    from ..perception import load_estimator
    from .sweep_spec import estimator_fingerprint

    eca = eca if kind == "hybrid" else None  # the option is the hybrid's only (the standard loop ignores it elsewhere)
    key = (kind, models_dir, int(threads), tuple(map_size_px), eca, estimator_fingerprint(kind, models_dir, eca))
    if key not in _CACHE:
        _CACHE[key] = load_estimator(kind, models_dir=models_dir, threads=threads, map_size_px=map_size_px,
                                     eca_path=eca)
    return _CACHE[key]


def _int8_session(det):
    from .sweep_spec import content_sha256

    key = ("int8", str(det.model_path), content_sha256(Path(det.model_path)))  # a retrained fp32 file: a new session
    if key not in _CACHE:
        import onnxruntime as ort

        from ..perception.detectors import cpu_session_options

        _CACHE[key] = ort.InferenceSession(str(int8_model(det)), sess_options=cpu_session_options(1),
                                           providers=["CPUExecutionProvider"])
    return _CACHE[key]


class LockstepPerception:
    """Batches the frames of several runs (threads) and perceives them together (ECA, detectors, ROI)."""

    def __init__(self, estimator, n_runs: int, *, roi: bool, int8: bool = False, roi_px: int = ROI_DEFAULT_PX,
                 eca_interval: int = 1):
        self.est = estimator
        self.kind = estimator.kind
        self.eca_interval = int(eca_interval)
        self._schedules: dict[int, Any] = {}  # per run slot: its EcaSchedule (hybrid), as make_measurement's
        self.roi = None
        if roi and self.kind in ("yolo", "hybrid"):
            yolo = estimator.detector if self.kind == "yolo" else estimator.detectors["yolo"]
            self.roi = RoiDetector(yolo, crop_hw=(roi_px, roi_px), align=ROI_SIZES[int(roi_px)],
                                   session=_int8_session(yolo) if int8 else None)
        self._cv = threading.Condition()
        self._pending: dict[int, tuple] = {}
        self._results: dict[int, Any] = {}
        self._active = int(n_runs)
        self.batches = 0

    # ---- thread side
    def request(self, run: int, image: np.ndarray, prior_px, first: bool):
        with self._cv:
            self._pending[run] = (image, None if prior_px is None else np.asarray(prior_px, float), first)
            if len(self._pending) >= self._active:
                self._flush()
            while run not in self._results:
                self._cv.wait()
            out = self._results.pop(run)
        if isinstance(out, BaseException):
            raise out
        return out

    def finished(self) -> None:
        with self._cv:
            self._active -= 1
            if self._pending and len(self._pending) >= self._active:
                self._flush()

    # ---- batch side (called with the lock held; every other unfinished run is waiting)
    def _flush(self) -> None:
        reqs, self._pending = self._pending, {}
        try:
            out = self.perceive(reqs)
        except BaseException as exc:  # hand the error to every waiting run
            out = {k: exc for k in reqs}
        self._results.update(out)
        self.batches += 1
        self._cv.notify_all()

    def perceive(self, reqs: dict[int, tuple]) -> dict[int, dict]:
        """Perceive one batch: ``reqs`` maps a run's slot to ``(image, prior_px or None, first frame)``;
        returns per slot the estimate (position_px, model, confidence, n_detections, per-frame timings
        of this batch, full_frame, and ``raw``: the frame's kept network output for :func:`in_gate_frame`)."""
        ids = list(reqs)
        priors = [reqs[i][1] for i in ids]
        out = self.perceive_batch(ids, np.stack([reqs[i][0] for i in ids]), priors, [reqs[i][2] for i in ids])
        pos, t = out["position_px"], out["timings"]
        return {i: {"position_px": None if math.isnan(pos[k, 0]) else pos[k].copy(), "model": str(out["model"][k]),
                    "confidence": float(out["confidence"][k]), "n_detections": int(out["n_detections"][k]),
                    "timings": t, "full_frame": bool(out["full_frame"][k]), "raw": out["raw"][k]}
                for k, i in enumerate(ids)}

    def perceive_batch(self, ids: Sequence[int], images: np.ndarray, priors, first) -> dict[str, Any]:
        """Perceive the frames ``images`` (B, H, W, 3) of the run slots ``ids``: ``priors[k]`` is slot k's
        predicted position (px, or None: no crop), ``first[k]`` whether it is that run's first frame. Returns
        arrays over the batch: ``position_px`` (B, 2; NaN where no estimate), ``model`` (str), ``confidence``,
        ``n_detections``, ``full_frame``, ``timings`` (ms per frame, one dict: every frame's share), and ``raw``
        (a list: per frame the detector that ran, its network output for that frame, views into the batch's, and
        the crop's offset in input px, or None for a full frame)."""
        b = len(ids)
        t0 = time.perf_counter()
        if self.kind == "hybrid" and self.eca_interval == 1:  # the ECA on every frame (the paper's)
            eca = self.est.eca
            probs = np.concatenate([eca.prob_rtdetr_batch(images[k:k + ECA_CHUNK]) for k in range(0, b, ECA_CHUNK)])
            models = np.where(probs >= self.est.threshold, "rtdetr", "yolo")
            dets = self.est.detectors
        elif self.kind == "hybrid":  # each run's EcaSchedule, as make_measurement's
            from ..perception.estimators import EcaSchedule

            eca = self.est.eca
            scheds = []
            for i, f in zip(ids, first):
                if f or i not in self._schedules:  # a run's first frame: a new schedule
                    self._schedules[i] = EcaSchedule(self.eca_interval)
                scheds.append(self._schedules[i])
            due = np.array([s.due() for s in scheds], dtype=bool)
            probs = np.array([s.held[1] if s.held is not None else np.nan for s in scheds])
            models = np.array([s.held[0] if s.held is not None else "yolo" for s in scheds], dtype=object)
            idx = np.flatnonzero(due)
            if len(idx):
                sub = images[idx]
                p = np.concatenate([eca.prob_rtdetr_batch(sub[k:k + ECA_CHUNK]) for k in range(0, len(idx), ECA_CHUNK)])
                for j, k in enumerate(idx):
                    probs[k] = p[j]
                    models[k] = "rtdetr" if p[j] >= self.est.threshold else "yolo"
                    scheds[k].record(models[k], p[j])
            models = models.astype(str)
            dets = self.est.detectors
        else:
            probs = None
            models = np.full(b, self.kind)
            dets = {self.kind: self.est.detector}
        t_eca = (time.perf_counter() - t0) * 1e3 / b if probs is not None else 0.0
        results: list[Any] = [None] * b
        raw: list[Any] = [None] * b  # per frame: (detector, its network output, crop offset or None): the in-gate score
        stage = {s: 0.0 for s in ("pre", "infer", "post")}
        full_frame = np.zeros(b, dtype=bool)
        if self.roi is not None:
            idx = [k for k in range(b) if models[k] == "yolo" and not first[k] and priors[k] is not None]
            if idx:
                rr, tm = self.roi.detect_batch(images[idx], np.stack([priors[k] for k in idx]))
                outs, offsets = self.roi.last_batch
                for j, (k, r) in enumerate(zip(idx, rr)):
                    results[k] = r
                    if r is not None:
                        raw[k] = ("yolo", outs[j], offsets[j])
                for s in stage:
                    stage[s] += tm[s] * len(idx)
        for name in ("yolo", "rtdetr"):
            idx = [k for k in range(b) if models[k] == name and results[k] is None]
            if idx:
                rr = dets[name].detect_batch(images[idx])
                outs = dets[name].last_batch_output
                for j, (k, r) in enumerate(zip(idx, rr)):
                    results[k] = r
                    raw[k] = (name, outs[j], None)
                    full_frame[k] = True
                    for s in stage:
                        stage[s] += r.timings_ms.get(s, 0.0)
        t = {s: v / b for s, v in stage.items()}  # every frame's share of the batch: one dict for all (read-only)
        t["eca"] = t_eca
        pos, conf, n = from_results(results, self.est.map_size_px)
        t["total"] = (time.perf_counter() - t0) * 1e3 / b
        return {"position_px": pos, "model": models.astype(str), "confidence": conf, "n_detections": n,
                "full_frame": full_frame, "timings": t, "raw": raw}


def from_results(results: Sequence, map_size_px) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The estimators' ``_from_result`` of every frame at once: (B, 2) the best box's centre (px; NaN where the
    frame has no box or the centre is off the ``map_size_px`` map), (B,) its confidence (0 without a box),
    (B,) the number of boxes. The same arithmetic (tests/experiments/test_sweep_fast_frames.py)."""
    b = len(results)
    xyxy = np.full((b, 4), np.nan)
    conf = np.zeros(b)
    n = np.zeros(b, dtype=np.int64)
    for k, res in enumerate(results):
        d = res.detections
        m = d.xyxy.shape[0]
        if m:
            j = int(np.argmax(d.confidence)) if m > 1 else 0  # Detections.best
            xyxy[k] = d.xyxy[j]
            conf[k] = d.confidence[j]
            n[k] = m
    pos = np.empty((b, 2))
    pos[:, 0] = (xyxy[:, 0] + xyxy[:, 2]) / 2.0  # Detections.centers_px
    pos[:, 1] = (xyxy[:, 1] + xyxy[:, 3]) / 2.0
    w, h = map_size_px
    off = ~((0.0 <= pos[:, 0]) & (pos[:, 0] <= w) & (0.0 <= pos[:, 1]) & (pos[:, 1] <= h))
    pos[off] = np.nan
    return pos, conf, n


def _fast_run(run, perc: LockstepPerception, slot: int, rows: list, errors: list):
    from ..closedloop.camera import OUT_OF_VIEW, ClosedLoopResult
    from ..control import CallbackMeasurement
    from ..closedloop.simulate import simulate
    from .sweep_rows import flatten_summary, params_row

    row = params_row(run)
    t0 = time.perf_counter()
    try:
        sc, opts, scen, cam = run_camera(run, perc.est.render_scale)
        counts = {"roi": 0, "full": 0}
        holder: dict[str, Any] = {}

        def frame_fn(true_px, t, frame_index):
            holder["raw"] = None
            if not scen.map.contains(true_px):
                return OUT_OF_VIEW
            m = holder["m"]  # with motion blur: true_px is the mid-exposure label, streaked along the robot's velocity
            tr = time.perf_counter()
            image = cam.render(true_px, frame_index, velocity_px_s=m.velocity_px_s if m.label_delay_s > 0 else None)
            t_render = (time.perf_counter() - tr) * 1e3
            r = perc.request(slot, image, m.prior_px, first=(m.log.n_frames == 0))
            holder["raw"] = r["raw"]
            counts["full" if r["full_frame"] else "roi"] += 1
            return frame_estimate(r, t_render)

        def in_gate_fn(prior_px, radius_px, min_score):
            """A weaker box of the frame frame_fn just perceived inside the gate (LoopConfig.gate_score), or None."""
            return in_gate_frame(perc.est, holder["raw"], prior_px, radius_px, min_score)

        # the same measurement seam as run_closed_loop: every loop setting (gate, between frames, odometry,
        # latency, in-gate score) comes from the effective LoopConfig
        loop = opts.loop_config
        m = CallbackMeasurement(frame_fn, rate_hz=opts.camera_rate_hz or None, loop=loop,
                                label_delay_s=cam.label_delay_s,
                                in_gate_fn=in_gate_fn if loop.gate_score is not None else None)
        holder["m"] = m
        sim = simulate(sc, measurement=m, baseline=run.baseline, t_final=run.t_final)
        res = ClosedLoopResult(sim=sim, options=opts, camera=cam, wall_s=time.perf_counter() - t0)
        summ = res.summary()
        summ.pop("start_px", None)
        summ["roi_frames"] = counts["roi"]
        summ["roi_full_frames"] = counts["full"]
        row.update(flatten_summary(summ))
        row["status"], row["error"] = "ok", None
    except Exception as exc:
        import traceback

        row["status"] = "error"
        row["error"] = f"{type(exc).__name__}: {exc}\n{traceback.format_exc(limit=3)}"
    finally:
        perc.finished()  # exactly once per run, so the others' batches never wait for it
    row["run_wall_s"] = time.perf_counter() - t0
    rows[slot] = row


# LoopOptions fields the fast loop implements exactly as run_closed_loop does; any other field (an option added
# to the loop later, e.g. a preset or latency) that is not at its default sends the run to the standard loop.
FAST_OPTION_FIELDS = frozenset({"detector", "camera_rate_hz", "loop", "between_frames", "background", "occlusion",
                                "seed", "threads", "models_dir", "gate_px", "gate_reset_frames", "odometry_scale",
                                "odometry_heading_error_deg", "latency_ms", "noise_px", "dropout_prob",
                                "outlier_prob", "outlier_px", "eca_interval", "gate_score", "gate_score_motion",
                                "eca", "gate_reset", "gate_reset_tol_px", "gate_reset_scale_bound",
                                "gate_reset_heading_bound_deg"})
# (the gate reset's settings, like the in-gate score's, are decided by each run's own Measurement on the per-robot
# path; VectorFrames.applies stands aside for any reset but "any")


# Scenario sections the fast loop reads as run_closed_loop does; a section added later (e.g. a [loop] table)
# that differs from its default sends the run to the standard loop as well.
FAST_SCENARIO_SECTIONS = frozenset({"map", "robot", "obstacle", "source", "controller", "field", "sim", "world",
                                    "camera", "degrade"})


def _unsupported_options(options, scenario=None) -> list[str]:
    import dataclasses

    from ..closedloop.camera import LoopOptions
    from ..world.scenario import paper_scenario

    defaults = LoopOptions()
    out = sorted(f.name for f in dataclasses.fields(LoopOptions)
                 if f.name not in FAST_OPTION_FIELDS and f.name in options
                 and options[f.name] != getattr(defaults, f.name))
    # the loop's second opinion needs the standard loop's frames (also when it comes with a whole loop configuration
    # rather than as its own option); the in-gate score (gate_score, gate_score_motion) the fast loop implements
    names = {f.name for f in dataclasses.fields(LoopOptions)}
    try:
        cfg = LoopOptions(**{k: v for k, v in options.items() if k in names}).loop_config
    except (ValueError, TypeError):
        cfg = None  # a bad option: the standard loop reports it
    if cfg is not None and options.get("detector") in ("hybrid", "cascade") and cfg.second_opinion != "off" \
            and "second_opinion" not in out:
        out.append("second_opinion")
    if scenario is not None:
        base = paper_scenario().to_dict()
        out += sorted(f"[{sec}]" for sec, tab in scenario.items()
                      if sec not in FAST_SCENARIO_SECTIONS and tab != base.get(sec))
    return out


def execute_fast(runs: Sequence) -> list[dict]:
    """Rows of ``runs`` (RunSpecs) with the fast loop: runs of a perception detector in lockstep
    groups (same detector and models, the hybrid's ECA option included), the others (exact, noisy, oracle,
    cascade) with the standard loop.
    Runs that share the scene's controller and loop (:func:`~sourceseek.experiments.sweep_lockstep.lockstep_key`)
    go through the vectorised driver (``[sweep] vector = true``, the default), the others through
    one thread per run."""
    from .sweep_lockstep import lockstep_key, vectorisable
    from .sweep_rows import execute_one

    vector_ok = all(bool(r.fast.get("vector", True)) for r in runs)

    out: dict[str, dict] = {}
    groups: dict[tuple, list] = {}
    for r in runs:
        det = r.options.get("detector")
        unknown = _unsupported_options(r.options, r.scenario)
        if unknown:  # a loop option this fast path does not implement: the standard loop, never a silent change
            row = execute_one(r)
            row["fast.fallback"] = f"standard loop: the fast loop does not implement {', '.join(unknown)}"
            out[r.run_id] = row
        elif det in FAST_DETECTORS:
            key = (det, r.options.get("models_dir"), int(r.options.get("threads", 1)),
                   bool(r.fast.get("roi", True)), bool(r.fast.get("int8", False)),
                   int(r.fast.get("roi_px", ROI_DEFAULT_PX)), int(r.options.get("eca_interval", 1)),
                   r.options.get("eca") if det == "hybrid" else None)
            vec = lockstep_key(r) if vector_ok and vectorisable(r) else None
            groups.setdefault((key, vec), []).append(r)
        else:
            out[r.run_id] = execute_one(r)
    # a vectorised group of one run gains nothing over the threaded lockstep: merge those back
    merged: dict[tuple, list] = {}
    for (key, vec), rs in groups.items():
        merged.setdefault((key, vec if vec is not None and len(rs) > 1 else None), []).extend(rs)
    for (key, vec), rs in merged.items():
        (det, models_dir, threads, roi, int8, roi_px, eca_interval, eca), vector = key, vec is not None
        w = float(rs[0].scenario["map"]["width"])
        h = float(rs[0].scenario["map"]["height"])
        try:
            est = _estimator(det, models_dir, threads, (w, h), eca)
        except Exception as exc:  # e.g. an ECA file that is not there: every run of the group is an error row
            from .sweep_rows import params_row

            for r in rs:
                out[r.run_id] = {**params_row(r), "status": "error", "error": f"{type(exc).__name__}: {exc}",
                                 "run_wall_s": 0.0}
            continue
        perc = LockstepPerception(est, len(rs), roi=roi, int8=int8, roi_px=roi_px,
                                  eca_interval=eca_interval)
        if vector:
            from .sweep_lockstep import run_lockstep

            for r, row in zip(rs, run_lockstep(rs, perc)):
                row["lockstep_batch"] = len(rs)
                row["fast.driver"] = "vector"
                out[r.run_id] = row
            continue
        rows: list = [None] * len(rs)
        errors: list = []
        threads_ = [threading.Thread(target=_fast_run, args=(r, perc, k, rows, errors), daemon=True)
                    for k, r in enumerate(rs)]
        for t in threads_:
            t.start()
        for t in threads_:
            t.join()
        for r, row in zip(rs, rows):
            row["lockstep_batch"] = len(rs)
            out[r.run_id] = row
    return [out[r.run_id] for r in runs]
