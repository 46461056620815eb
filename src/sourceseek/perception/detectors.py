"""Torch-free detectors: ONNX models served with onnxruntime, our own pre/post-processing.

Each shipped model (``models/yolo.onnx``, ``models/rtdetr.onnx``) carries sourceseek metadata
that fixes the whole geometry, so serving needs nothing but numpy and onnxruntime:

* ``image_hw``  — (H, W) of the camera image it expects: the map (60 x 100 px) rendered by
  :class:`sourceseek.world.Camera` at ``render_scale`` (2 -> 120 x 200);
* ``input_hw``  — (H, W) of the network input;
* ``preprocess`` — ``"letterbox"`` (both shipped detectors: aspect-preserving resize, centred grey
  padding, as ultralytics trains YOLO and as ``training.LetterboxRTDETRTrainer`` trains RT-DETR) or
  ``"stretch"`` (ultralytics' own RT-DETR training stretches every image to a square; a model
  trained that way is served the same way, each axis undone separately);
* ``boxes``     — the output layout, (B, K, 6) either ``xyxy_input_px`` (YOLOv10 one-to-one
  head) or ``cxcywh_normalized`` (RT-DETR decoder), then score and class.

The resize is bilinear with half-pixel centres (the same sampling as OpenCV's
``INTER_LINEAR``, which ultralytics trains with), and box coordinates are mapped back with
the exact continuous inverse of resize + pad, then divided by ``render_scale``: boxes come
out in **map pixels**.

Usage::

    det = load_detector("yolo")                 # the shipped model
    res = det.detect(camera.render(p_px))       # DetectionResult
    i = res.detections.best()                   # None: no detection this frame
"""

from __future__ import annotations

from sourceseek.errors import ModelFileError, SourceseekError  # ModelFileError: a missing/corrupt/foreign model file

import json
import os
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Literal, Sequence

import numpy as np

from sourceseek.config import DETECTOR_KINDS
from sourceseek.perception.detections import DetectionResult, Detections
from sourceseek.perception.thresholds import is_score

__all__ = [
    "DetectorError",
    "ModelFileError",
    "DetectorGeometry",
    "OnnxDetector",
    "load_detector",
    "default_model_path",
    "DETECTOR_KINDS",
    "MODELS_DIR",
    "rebuild_command",
    "bilinear_resize",
]

MODELS_DIR = Path(__file__).resolve().parent / "models"
METADATA_PREFIX = "sourceseek."
FORMAT_VERSION = "1"
PAD_VALUE = 114  # ultralytics LetterBox fill (grey)
PRE_CHUNK = 8
"""OnnxDetector.detect_batch resizes at most this many frames at a time (measured: 64 frames 40 ms at once,
16 ms in chunks of 8; the output is the same, frame by frame)."""

DetectorKind = Literal["yolo", "rtdetr"]
# Output layouts: (B, K, 6) one-to-one heads, or YOLO's dense one-to-many head (B, 4 + nc, anchors) + our NMS.
BOX_FORMATS = ("xyxy_input_px", "cxcywh_normalized", "cxcywh_input_px_dense")


class DetectorError(SourceseekError, ValueError):
    """Bad input to a detector (image shape, dtype, batch layout). The message names the fix."""


def rebuild_command(kind: str) -> str:
    """The shell command that rebuilds and ships the model of ``kind``."""
    return (f"sourceseek dataset --out DATA_DIR ...  then  "
            f"sourceseek train {kind} --data DATA_DIR --out RUN_DIR --ship")


def default_model_path(kind: str) -> Path:
    """Path of the shipped model of ``kind`` inside the package."""
    if kind not in DETECTOR_KINDS:
        raise DetectorError(f"detector kind {kind!r} is unknown. Fix: use one of {', '.join(DETECTOR_KINDS)}")
    return MODELS_DIR / f"{kind}.onnx"


# --------------------------------------------------------------------------- geometry


def _resize_taps(n_src: int, n_dst: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Linear-interpolation taps along one axis, half-pixel centres (OpenCV INTER_LINEAR)."""
    scale = n_src / n_dst
    f = (np.arange(n_dst, dtype=np.float64) + 0.5) * scale - 0.5
    i0 = np.floor(f).astype(np.int64)
    w1 = f - i0
    low = i0 < 0
    i0[low], w1[low] = 0, 0.0
    high = i0 >= n_src - 1
    i0[high], w1[high] = n_src - 1, 0.0
    i1 = np.minimum(i0 + 1, n_src - 1)
    return i0, i1, w1.astype(np.float32)


def bilinear_resize(images: np.ndarray, out_hw: tuple[int, int]) -> np.ndarray:
    """Resize (..., H, W, C) uint8/float images to (..., h, w, C) float32, bilinear, half-pixel centres.

    Matches OpenCV ``cv2.resize(..., interpolation=INTER_LINEAR)`` (no anti-aliasing) up to
    its fixed-point rounding; values stay in 0..255.
    """
    h_in, w_in = images.shape[-3], images.shape[-2]
    h_out, w_out = int(out_hw[0]), int(out_hw[1])
    x = images.astype(np.float32, copy=False)
    if (h_out, w_out) == (h_in, w_in):
        return x.copy() if x is images else x
    y0, y1, wy = _resize_taps(h_in, h_out)
    x0, x1, wx = _resize_taps(w_in, w_out)
    rows0 = np.take(x, y0, axis=-3)
    rows1 = np.take(x, y1, axis=-3)
    wy = wy[:, None, None]
    rows = rows0 + (rows1 - rows0) * wy
    c0 = np.take(rows, x0, axis=-2)
    c1 = np.take(rows, x1, axis=-2)
    return c0 + (c1 - c0) * wx[:, None]


@dataclass(frozen=True)
class DetectorGeometry:
    """How a camera image maps to the network input and back (all integers in pixels).

    ``image_hw``: camera image (H, W). ``input_hw``: network input (H, W). ``resized_hw``:
    the image after resizing, before padding. ``pad_top``, ``pad_left``: padding (letterbox).
    ``render_scale``: camera pixels per map pixel.
    """

    image_hw: tuple[int, int]
    input_hw: tuple[int, int]
    resized_hw: tuple[int, int]
    pad_top: int
    pad_left: int
    render_scale: int
    preprocess: Literal["letterbox", "stretch"]

    @classmethod
    def build(cls, *, image_hw, input_hw, render_scale: int, preprocess: str) -> "DetectorGeometry":
        ih, iw = int(image_hw[0]), int(image_hw[1])
        nh, nw = int(input_hw[0]), int(input_hw[1])
        if preprocess == "stretch":
            return cls((ih, iw), (nh, nw), (nh, nw), 0, 0, int(render_scale), "stretch")
        if preprocess != "letterbox":
            raise ModelFileError(f"unknown preprocess {preprocess!r} in model metadata")
        # ultralytics LetterBox: r = min ratio, new_unpad = round(w r), round(h r), centred padding.
        r = min(nh / ih, nw / iw)
        rw, rh = max(round(iw * r), 1), max(round(ih * r), 1)
        dw, dh = (nw - rw) / 2, (nh - rh) / 2
        top, left = round(dh - 0.1), round(dw - 0.1)
        return cls((ih, iw), (nh, nw), (rh, rw), int(top), int(left), int(render_scale), "letterbox")

    @property
    def map_size_px(self) -> tuple[float, float]:
        """(width, height) of the map in map pixels."""
        return (self.image_hw[1] / self.render_scale, self.image_hw[0] / self.render_scale)

    def to_input(self, images: np.ndarray) -> np.ndarray:
        """(B, H, W, 3) uint8 RGB -> (B, 3, h, w) float32 in [0, 1] network input."""
        resized = bilinear_resize(images, self.resized_hw)
        np.rint(resized, out=resized)  # the training images went through uint8 after resizing
        if self.preprocess == "letterbox" and self.resized_hw != self.input_hw:
            b = images.shape[0]
            canvas = np.full((b, *self.input_hw, 3), PAD_VALUE, dtype=np.float32)
            canvas[:, self.pad_top:self.pad_top + self.resized_hw[0],
                   self.pad_left:self.pad_left + self.resized_hw[1]] = resized
            resized = canvas
        out = np.ascontiguousarray(resized.transpose(0, 3, 1, 2))
        out *= np.float32(1.0 / 255.0)
        return out

    def input_xyxy_to_map(self, xyxy: np.ndarray) -> np.ndarray:
        """(N, 4) boxes in network-input pixels -> map pixels (exact inverse of resize + pad)."""
        sx = self.image_hw[1] / self.resized_hw[1] / self.render_scale
        sy = self.image_hw[0] / self.resized_hw[0] / self.render_scale
        out = np.empty_like(xyxy, dtype=np.float64)
        out[:, [0, 2]] = (xyxy[:, [0, 2]] - self.pad_left) * sx
        out[:, [1, 3]] = (xyxy[:, [1, 3]] - self.pad_top) * sy
        return out

    def map_xy_to_input(self, xy: np.ndarray) -> np.ndarray:
        """(N, 2) points in map pixels -> network-input pixels (the inverse of :meth:`input_xyxy_to_map`)."""
        xy = np.asarray(xy, dtype=np.float64).reshape(-1, 2)
        sx = self.image_hw[1] / self.resized_hw[1] / self.render_scale
        sy = self.image_hw[0] / self.resized_hw[0] / self.render_scale
        return np.stack([xy[:, 0] / sx + self.pad_left, xy[:, 1] / sy + self.pad_top], axis=1)


def _detections(xyxy: np.ndarray, confidence: np.ndarray, class_id: np.ndarray) -> Detections:
    """A :class:`Detections` of arrays the caller has checked as ``Detections.__post_init__`` would (finite,
    x1 <= x2, y1 <= y2, shapes (N, 4), (N,), (N,), dtypes float64 / float64 / int64), without checking again:
    read-only copies, as the checked constructor stores them."""
    d = object.__new__(Detections)
    for name, v in (("xyxy", xyxy), ("confidence", confidence), ("class_id", class_id)):
        a = np.array(v, copy=True)
        a.setflags(write=False)
        object.__setattr__(d, name, a)
    return d


def _iou_one(box: np.ndarray, boxes: np.ndarray) -> np.ndarray:
    iw = np.maximum(np.minimum(box[2], boxes[:, 2]) - np.maximum(box[0], boxes[:, 0]), 0)
    ih = np.maximum(np.minimum(box[3], boxes[:, 3]) - np.maximum(box[1], boxes[:, 1]), 0)
    inter = iw * ih
    area = np.maximum(boxes[:, 2] - boxes[:, 0], 0) * np.maximum(boxes[:, 3] - boxes[:, 1], 0)
    a0 = max(box[2] - box[0], 0) * max(box[3] - box[1], 0)
    return inter / np.maximum(a0 + area - inter, 1e-12)


def nms_xyxy(xyxy: np.ndarray, score: np.ndarray, iou_threshold: float) -> np.ndarray:
    """Greedy non-maximum suppression; returns kept indices, highest score first."""
    order = np.argsort(-score, kind="stable")
    keep = []
    x1, y1, x2, y2 = xyxy.T
    area = np.maximum(x2 - x1, 0) * np.maximum(y2 - y1, 0)
    while order.size:
        i = order[0]
        keep.append(i)
        rest = order[1:]
        iw = np.maximum(np.minimum(x2[i], x2[rest]) - np.maximum(x1[i], x1[rest]), 0)
        ih = np.maximum(np.minimum(y2[i], y2[rest]) - np.maximum(y1[i], y1[rest]), 0)
        inter = iw * ih
        iou = inter / np.maximum(area[i] + area[rest] - inter, 1e-12)
        order = rest[iou <= iou_threshold]
    return np.asarray(keep, dtype=np.int64)


# --------------------------------------------------------------------------- detector


def _read_metadata(path: Path, session) -> dict[str, str]:
    meta = session.get_modelmeta().custom_metadata_map
    ours = {k[len(METADATA_PREFIX):]: v for k, v in meta.items() if k.startswith(METADATA_PREFIX)}
    return ours


def _parse_hw(path: Path, key: str, value: str | None) -> tuple[int, int]:
    try:
        h, w = (int(v) for v in str(value).split(","))
    except (TypeError, ValueError):
        raise ModelFileError(f"{path}: metadata {METADATA_PREFIX}{key}={value!r} is not 'H,W'. "
                             f"The file was not exported by sourceseek or is damaged; rebuild it") from None
    return h, w


def cpu_session_options(threads: int):
    """onnxruntime options for batch-1 CPU serving: ``threads`` intra-op threads, sequential
    execution, all graph optimisations, warnings and errors only (shared by detectors and the ECA)."""
    import onnxruntime as ort

    opts = ort.SessionOptions()
    opts.intra_op_num_threads = int(threads)
    opts.inter_op_num_threads = 1
    opts.execution_mode = ort.ExecutionMode.ORT_SEQUENTIAL
    opts.graph_optimization_level = ort.GraphOptimizationLevel.ORT_ENABLE_ALL
    opts.log_severity_level = 3
    return opts


class OnnxDetector:
    """A detector served by onnxruntime. Construct with :func:`load_detector`.

    Attributes: ``kind`` ("yolo" | "rtdetr"), ``model_path``, ``input_shape`` (H, W) of the camera
    image it expects, ``render_scale`` (Camera scale it was trained at), ``network_input_hw``,
    ``conf_threshold``, ``geometry``, ``metadata`` (all sourceseek metadata, strings),
    ``counters`` (frames, no_detection, multiple_detections, off_map_detections).
    """

    def __init__(self, model_path: str | os.PathLike, *, kind: str | None = None, threads: int = 1,
                 conf_threshold: float = 0.25, box_fusion: bool | None = None, phase_correction: bool = True):
        path = Path(model_path)
        if isinstance(threads, bool) or not isinstance(threads, (int, np.integer)) or threads < 1:
            raise DetectorError(f"threads must be an integer >= 1, got {threads!r}. Fix: pass threads=1 (or the cores "
                                f"to use)")
        if not is_score(conf_threshold, low_open=False):
            raise DetectorError(f"conf_threshold must be a score in [0, 1], got {conf_threshold!r}. Fix: leave it out "
                                f"for the model file's calibrated threshold, or give e.g. 0.5")
        hint_kind = kind or path.stem
        rebuild = rebuild_command(hint_kind if hint_kind in DETECTOR_KINDS else "yolo|rtdetr")
        if not path.is_file():
            raise ModelFileError(f"model file {path} not found. Rebuild it: {rebuild}")
        import onnxruntime as ort

        opts = cpu_session_options(threads)
        try:
            session = ort.InferenceSession(str(path), sess_options=opts, providers=["CPUExecutionProvider"])
        except Exception as exc:  # onnxruntime raises its own Fail/InvalidProtobuf types
            raise ModelFileError(f"model file {path} is corrupt or not an ONNX model ({type(exc).__name__}: "
                                 f"{str(exc)[:200]}). Rebuild it: {rebuild}") from None
        meta = _read_metadata(path, session)
        if "kind" not in meta:
            raise ModelFileError(f"{path} has no sourceseek metadata (not exported by sourceseek.perception."
                                 f"training.export_onnx). Rebuild it: {rebuild}")
        if meta.get("format_version") != FORMAT_VERSION:
            raise ModelFileError(f"{path}: sourceseek metadata format {meta.get('format_version')!r}, this code "
                                 f"reads {FORMAT_VERSION!r}. Rebuild it: {rebuild}")
        if kind is not None and meta["kind"] != kind:
            raise ModelFileError(f"{path} holds a {meta['kind']!r} detector, not {kind!r}. "
                                 f"Fix: pass the {kind} model file, or rebuild it: {rebuild_command(kind)}")
        self.kind: str = meta["kind"]
        self.model_path = path
        self.metadata = dict(meta)
        self.conf_threshold = float(conf_threshold)
        try:
            render_scale = int(meta["render_scale"])
        except (KeyError, ValueError):
            raise ModelFileError(f"{path}: metadata render_scale missing or not an integer. Rebuild it: {rebuild}") from None
        image_hw = _parse_hw(path, "image_hw", meta.get("image_hw"))
        input_hw = _parse_hw(path, "input_hw", meta.get("input_hw"))
        self.geometry = DetectorGeometry.build(image_hw=image_hw, input_hw=input_hw, render_scale=render_scale,
                                               preprocess=meta.get("preprocess", ""))
        try:
            cx, cy = (float(v) for v in meta.get("center_correction_px", "0,0").split(","))
        except ValueError:
            raise ModelFileError(f"{path}: metadata center_correction_px={meta.get('center_correction_px')!r} is "
                                 f"not 'dx,dy'. Rebuild it: {rebuild}") from None
        # constant shift (map px) added to every box, calibrated on the training set's val split
        self.center_correction_px = np.array([cx, cy, cx, cy], dtype=np.float64)
        # position-phase-dependent shift (sourceseek.perception.subpixel), after the constant one; None: none
        self.phase_correction = None
        if phase_correction and meta.get("phase_correction"):
            from sourceseek.perception.subpixel import PhaseCorrection, PhaseCorrectionError

            try:
                self.phase_correction = PhaseCorrection.from_json(meta["phase_correction"])
            except PhaseCorrectionError as exc:
                raise ModelFileError(f"{path}: {exc}. Rebuild it: {rebuild}") from None
        self.box_format = meta.get("boxes", "")
        self.iou_threshold = float(meta.get("nms_iou", "0.7"))
        self.fuse_iou = float(meta.get("fuse_iou", "0.5"))
        self.fuse_min_score = float(meta.get("fuse_min_score", "0.02"))
        # box fusion (dense head only): see _decode_dense; default from the model's metadata
        self.box_fusion = (meta.get("box_fusion", "0") == "1") if box_fusion is None else bool(box_fusion)
        if self.box_format not in BOX_FORMATS:
            raise ModelFileError(f"{path}: unknown box format {self.box_format!r} in metadata. Rebuild it: {rebuild}")
        inp = session.get_inputs()[0]
        shape = list(inp.shape)
        if len(shape) != 4 or (isinstance(shape[1], int) and shape[1] != 3):
            raise ModelFileError(f"{path}: network input has shape {shape}, expected (B, 3, H, W). Rebuild it: {rebuild}")
        for axis, want in ((2, input_hw[0]), (3, input_hw[1])):
            if isinstance(shape[axis], int) and shape[axis] != want:
                raise ModelFileError(
                    f"{path}: the network was exported for input {shape[2]}x{shape[3]} but its metadata says "
                    f"{input_hw[0]}x{input_hw[1]}: it was exported for another input size. Rebuild it: {rebuild}")
        self._batch_dynamic = not isinstance(shape[0], int)
        self._session = session
        self._input_name = inp.name
        self._output_name = session.get_outputs()[0].name
        self.counters = {"frames": 0, "no_detection": 0, "multiple_detections": 0, "off_map_detections": 0}

    # ---- public properties

    @property
    def input_shape(self) -> tuple[int, int]:
        """(H, W) of the camera image this model expects (map 60 x 100 px times render_scale)."""
        return self.geometry.image_hw

    @property
    def render_scale(self) -> int:
        """Camera(scale=...) the model was trained at."""
        return self.geometry.render_scale

    @property
    def network_input_hw(self) -> tuple[int, int]:
        return self.geometry.input_hw

    @property
    def map_size_px(self) -> tuple[float, float]:
        """(width, height) of the map in map pixels."""
        return self.geometry.map_size_px

    def __repr__(self) -> str:
        return (f"OnnxDetector(kind={self.kind!r}, model={self.model_path.name!r}, image_hw={self.input_shape}, "
                f"input_hw={self.network_input_hw}, render_scale={self.render_scale})")

    # ---- inference

    def _check_images(self, images: np.ndarray, batched: bool) -> np.ndarray:
        h, w = self.input_shape
        want = f"({'B, ' if batched else ''}{h}, {w}, 3) uint8 RGB"
        fix = (f"render with sourceseek.world.Camera(..., scale={self.render_scale}) (map 60x100 px -> {h}x{w}); "
               f"a model for another image size must be trained and exported for it")
        if not isinstance(images, np.ndarray):
            raise DetectorError(f"{self.kind} detector expects a numpy array {want}, got {type(images).__name__}. "
                                f"Fix: {fix}")
        if images.dtype != np.uint8:
            raise DetectorError(f"{self.kind} detector expects dtype uint8 (0..255), got {images.dtype} with shape "
                                f"{images.shape}. Fix: pass the uint8 image from Camera.render (do not normalise)")
        ndim = 4 if batched else 3
        if images.ndim != ndim or images.shape[-3:] != (h, w, 3):
            raise DetectorError(f"{self.kind} detector expects shape {want}, got {images.shape}. Fix: {fix}")
        if batched and images.shape[0] == 0:
            raise DetectorError("detect_batch got an empty batch (B = 0). Fix: pass at least one image")
        return images

    def _run(self, x: np.ndarray) -> np.ndarray:
        if self._batch_dynamic or x.shape[0] == 1:
            return self._session.run([self._output_name], {self._input_name: x})[0]
        return np.concatenate([self._session.run([self._output_name], {self._input_name: x[i:i + 1]})[0]
                               for i in range(x.shape[0])], axis=0)

    def raw_outputs(self, images: np.ndarray) -> np.ndarray:
        """Network output for (B, H, W, 3) uint8 images, before any decoding (for tests): (B, K, 6) for
    one-to-one heads, (B, 4 + nc, anchors) for YOLO's dense head."""
        images = self._check_images(images, batched=True)
        return self._run(self.geometry.to_input(images))

    def _boxes_to_map(self, xyxy: np.ndarray) -> np.ndarray:
        """(N, 4) boxes in network-input px -> map px, with the constant centre correction and, where the
        model has one, the phase correction (a shift that depends on the box centre's phase on the
        network's stride grid; :mod:`sourceseek.perception.subpixel`)."""
        m = self.geometry.input_xyxy_to_map(xyxy) + self.center_correction_px
        if self.phase_correction is not None and len(m):
            c = np.stack([(xyxy[:, 0] + xyxy[:, 2]) / 2.0, (xyxy[:, 1] + xyxy[:, 3]) / 2.0], axis=1)
            with np.errstate(invalid="ignore"):
                s = self.phase_correction.shift_map_px(c)
            m[:, [0, 2]] += s[:, :1]
            m[:, [1, 3]] += s[:, 1:]
        return m

    def corrected_centers_px(self, raw_centers_px: np.ndarray) -> np.ndarray:
        """(N, 2) box centres in map px as the network gave them (no correction) -> with the model's constant
        centre correction and its phase correction, as :meth:`_boxes_to_map` applies them to boxes (for centres
        that come from elsewhere, e.g. eager ultralytics on the same checkpoint)."""
        raw = np.asarray(raw_centers_px, dtype=np.float64).reshape(-1, 2)
        out = raw + self.center_correction_px[:2]
        if self.phase_correction is not None:
            out = out + self.phase_correction.shift_map_px(self.geometry.map_xy_to_input(raw))
        return out

    def _decode(self, out: np.ndarray, conf: float | None = None) -> tuple[Detections, int]:
        """One image's output -> Detections in map pixels, off-map count. ``conf``: the score threshold
        (default :attr:`conf_threshold`)."""
        conf = self.conf_threshold if conf is None else float(conf)
        if self.box_format == "cxcywh_input_px_dense":
            return self._decode_dense(out, conf)
        if out.ndim != 2 or out.shape[1] < 6:
            raise ModelFileError(f"{self.model_path}: unexpected output shape {out.shape}, expected (K, 6). "
                                 f"Rebuild it: {rebuild_command(self.kind)}")
        score = out[:, 4].astype(np.float64)
        keep = np.isfinite(score) & (score >= conf)
        out = out[keep].astype(np.float64)
        if out.shape[0] == 0:
            return Detections.empty(), 0
        if self.box_format == "cxcywh_normalized":
            ih, iw = self.geometry.input_hw
            cx, cy = out[:, 0] * iw, out[:, 1] * ih
            hw_, hh = out[:, 2] * iw / 2, out[:, 3] * ih / 2
            xyxy = np.stack([cx - hw_, cy - hh, cx + hw_, cy + hh], axis=1)
        else:
            xyxy = out[:, :4]
        xyxy = self._boxes_to_map(xyxy)
        ok = np.all(np.isfinite(xyxy), axis=1)
        xyxy, out = xyxy[ok], out[ok]
        # guard against degenerate boxes (x2 < x1) from an untrained network
        x1, x2 = np.minimum(xyxy[:, 0], xyxy[:, 2]), np.maximum(xyxy[:, 0], xyxy[:, 2])
        y1, y2 = np.minimum(xyxy[:, 1], xyxy[:, 3]), np.maximum(xyxy[:, 1], xyxy[:, 3])
        det = Detections(np.stack([x1, y1, x2, y2], axis=1), out[:, 4], out[:, 5].round().astype(np.int64))
        w, h = self.map_size_px
        return det, int(det.off_map_mask(w, h).sum())

    def _decode_dense(self, out: np.ndarray, conf: float | None = None) -> tuple[Detections, int]:
        """YOLO one-to-many head (4 + nc, A): cx, cy, w, h in input px, class scores -> NMS -> Detections.

        With ``box_fusion``, each kept box is replaced by the score-weighted mean of all candidate
        boxes (score >= ``fuse_min_score``, same class) overlapping it with IoU > ``fuse_iou``. Why:
        the robot's box (8 x 5 input px) is smaller than the stride-8 anchor cell, and DFL can only
        regress a box that contains its anchor, so the single best box is biased toward its anchor
        row (errors up to 0.5 map px when the robot sits between two rows); the neighbouring
        anchors are biased the other way and the weighted mean cancels most of it.
        """
        if out.ndim != 2 or out.shape[0] < 5:
            raise ModelFileError(f"{self.model_path}: unexpected output shape {out.shape}, expected (4 + nc, anchors). "
                                 f"Rebuild it: {rebuild_command(self.kind)}")
        cls_scores = out[4:]
        cls = np.argmax(cls_scores, axis=0)
        score = cls_scores[cls, np.arange(cls_scores.shape[1])].astype(np.float64)
        finite = np.isfinite(score)
        conf = self.conf_threshold if conf is None else float(conf)
        if not np.any(finite & (score >= conf)):
            return Detections.empty(), 0
        floor = min(self.fuse_min_score, conf) if self.box_fusion else conf
        cand = finite & (score >= floor)
        b = out[:4, cand].astype(np.float64)
        score, cls = score[cand], cls[cand]
        xyxy = np.stack([b[0] - b[2] / 2, b[1] - b[3] / 2, b[0] + b[2] / 2, b[1] + b[3] / 2], axis=1)
        strong = np.flatnonzero(score >= conf)
        order = strong[nms_xyxy(xyxy[strong], score[strong], self.iou_threshold)]
        if self.box_fusion:
            fused = np.empty((order.size, 4))
            for n, i in enumerate(order):
                sel = (_iou_one(xyxy[i], xyxy) > self.fuse_iou) & (cls == cls[i])
                w = score[sel]
                fused[n] = (xyxy[sel] * w[:, None]).sum(axis=0) / w.sum()
            xyxy = fused
        else:
            xyxy = xyxy[order]
        score, cls = score[order], cls[order]
        det = Detections(self._boxes_to_map(xyxy), score,
                         cls.astype(np.int64))
        w, h = self.map_size_px
        return det, int(det.off_map_mask(w, h).sum())

    def decode_dense_batch(self, outs: np.ndarray, offsets=None) -> list[tuple[Detections, int]]:
        """``[self._decode_dense(o) for o in outs]`` for a batch of dense-head outputs (B, 4 + nc, A), computed
        for the whole batch in one numpy pass, with the same boxes, scores and classes to the last bit
        (``tests/perception/test_detectors.py`` compares the two). ``offsets``: (B, 2) input px (column, row)
        added to each frame's box centres (cx, cy) in float64 before decoding (the crop origins of
        :class:`~sourceseek.experiments.sweep_fast.RoiDetector`).

        Same arithmetic, element for element: the scores and boxes, greedy NMS (the highest remaining score
        first, ties to the lower anchor, suppressing IoU > ``iou_threshold``) one kept box per frame per
        iteration, and box fusion as masked running sums over the anchors in their order (numpy sums fewer
        than 8 terms sequentially, as the running sum does). A frame the running sums do not reproduce (a
        fusion of 8 or more boxes, numpy's pairwise order) or whose boxes the reference would refuse
        (non-finite, x2 < x1) is decoded by :meth:`_decode_dense` itself."""
        outs = np.asarray(outs)
        if outs.ndim != 3 or outs.shape[1] < 5:
            raise ModelFileError(f"{self.model_path}: unexpected output shape {outs.shape}, expected "
                                 f"(B, 4 + nc, anchors). Rebuild it: {rebuild_command(self.kind)}")
        B, _, A = outs.shape
        O = outs.astype(np.float64)
        if offsets is not None:
            off = np.asarray(offsets, dtype=np.float64).reshape(B, 2)
            O[:, 0] += off[:, :1]
            O[:, 1] += off[:, 1:]
        conf = self.conf_threshold
        S = O[:, 4:]
        cls = np.argmax(S, axis=1)  # (B, A)
        score = np.take_along_axis(S, cls[:, None], axis=1)[:, 0]
        with np.errstate(invalid="ignore", over="ignore"):
            finite = np.isfinite(score)
            strong = finite & (score >= conf)
            has = strong.any(axis=1)
            floor = min(self.fuse_min_score, conf) if self.box_fusion else conf
            cand = finite & (score >= floor)
            cx, cy, bw, bh = O[:, 0], O[:, 1], O[:, 2], O[:, 3]
            x1, y1, x2, y2 = cx - bw / 2, cy - bh / 2, cx + bw / 2, cy + bh / 2
            area = np.maximum(x2 - x1, 0) * np.maximum(y2 - y1, 0)
            rows = np.arange(B)
            remaining = strong.copy()
            kept: list[np.ndarray] = []  # per NMS iteration: the anchor kept in each frame, -1 when none
            while remaining.any():
                live = remaining.any(axis=1)
                i = np.argmax(np.where(remaining, score, -np.inf), axis=1)
                kept.append(np.where(live, i, -1))
                bx1, by1, bx2, by2 = (v[rows, i][:, None] for v in (x1, y1, x2, y2))
                iw = np.maximum(np.minimum(bx2, x2) - np.maximum(bx1, x1), 0)
                ih = np.maximum(np.minimum(by2, y2) - np.maximum(by1, y1), 0)
                inter = iw * ih
                iou = inter / np.maximum(area[rows, i][:, None] + area - inter, 1e-12)
                remaining &= iou <= self.iou_threshold
                remaining[rows, i] = False
            K = np.stack(kept, axis=1) if kept else np.full((B, 0), -1)  # (B, iterations)
            n_keep = (K >= 0).sum(axis=1)
            Kc = np.maximum(K, 0)
            boxes = np.stack([x1, y1, x2, y2], axis=2)  # (B, A, 4)
            fallback = np.zeros(B, dtype=bool)
            if self.box_fusion and K.shape[1]:
                a0 = area[rows[:, None], Kc]  # (B, iterations): the kept boxes' areas as _iou_one computes them
                kb = boxes[rows[:, None], Kc]  # (B, iterations, 4)
                iw = np.maximum(np.minimum(kb[:, :, None, 2], x2[:, None]) - np.maximum(kb[:, :, None, 0], x1[:, None]), 0)
                ih = np.maximum(np.minimum(kb[:, :, None, 3], y2[:, None]) - np.maximum(kb[:, :, None, 1], y1[:, None]), 0)
                inter = iw * ih
                iou = inter / np.maximum(a0[:, :, None] + area[:, None] - inter, 1e-12)
                sel = (iou > self.fuse_iou) & (cls[:, None] == cls[rows[:, None], Kc][:, :, None]) & cand[:, None]
                sel &= (K >= 0)[:, :, None]  # (B, iterations, A)
                w = np.where(sel, score[:, None], 0.0)
                num = np.cumsum(np.where(sel[..., None], boxes[:, None] * w[..., None], 0.0), axis=2)[:, :, -1]
                den = np.cumsum(w, axis=2)[:, :, -1]
                fused = num / np.where(den > 0, den, 1.0)[..., None]  # (B, iterations, 4)
                nsel = sel.sum(axis=2)
                fallback |= ((nsel >= 8) | ((K >= 0) & (nsel == 0))).any(axis=1)
                fallback |= (sel[..., None] & ~np.isfinite(boxes[:, None])).any(axis=(1, 2, 3))
            else:
                fused = boxes[rows[:, None], Kc]
            m = self._boxes_to_map(fused.reshape(-1, 4)).reshape(fused.shape)
            valid = K >= 0
            fallback |= (valid[..., None] & ~np.isfinite(m)).any(axis=(1, 2))
            fallback |= (valid & ((m[..., 2] < m[..., 0]) | (m[..., 3] < m[..., 1]))).any(axis=1)
            ctr_x, ctr_y = (m[..., 0] + m[..., 2]) / 2.0, (m[..., 1] + m[..., 3]) / 2.0
            w_px, h_px = self.map_size_px
            offmap = valid & ((ctr_x < 0) | (ctr_x > w_px) | (ctr_y < 0) | (ctr_y > h_px))
            n_off = offmap.sum(axis=1)
            kscore = score[rows[:, None], Kc]
            kcls = cls[rows[:, None], Kc].astype(np.int64)
        res: list[tuple[Detections, int]] = []
        empty = None
        for b in range(B):
            if fallback[b]:
                res.append(self._decode_dense(O[b]))
            elif not has[b]:
                if empty is None:
                    empty = Detections.empty()  # immutable: one for every frame without a box
                res.append((empty, 0))
            else:
                k = int(n_keep[b])
                res.append((_detections(m[b, :k], kscore[b, :k], kcls[b, :k]), int(n_off[b])))
        return res

    def _count(self, det: Detections, n_off: int) -> None:
        c = self.counters
        c["frames"] += 1
        c["no_detection"] += int(len(det) == 0)
        c["multiple_detections"] += int(len(det) > 1)
        c["off_map_detections"] += n_off

    def detect(self, image: np.ndarray) -> DetectionResult:
        """Detect the robot in one (H, W, 3) uint8 RGB camera image. Never raises for "nothing found"."""
        self._check_images(image, batched=False)
        t0 = time.perf_counter()
        x = self.geometry.to_input(image[None])
        t1 = time.perf_counter()
        out = self._run(x)
        t2 = time.perf_counter()
        det, n_off = self._decode(out[0])
        t3 = time.perf_counter()
        self._count(det, n_off)
        self.last_output = out[0]
        return DetectionResult(det, {"pre": (t1 - t0) * 1e3, "infer": (t2 - t1) * 1e3, "post": (t3 - t2) * 1e3},
                               n_off)

    def candidates(self, min_score: float) -> Detections:
        """The boxes of the frame :meth:`detect` last saw that score at least ``min_score`` (which may lie below
        :attr:`conf_threshold`), decoded again from its kept network output, in map px: no second inference.
        Empty before the first :meth:`detect` (:meth:`detect_batch` keeps its batch's output apart, for
        :meth:`candidates_from`). The loop's in-gate score
        (``LoopConfig.gate_score``) looks here for a weaker box near the robot's expected position."""
        out = getattr(self, "last_output", None)
        if out is None:
            _check_min_score(min_score)
            return Detections.empty()
        return self.candidates_from(out, min_score)

    def candidates_from(self, output: np.ndarray, min_score: float, *, offset=None) -> Detections:
        """The boxes of one frame's network output ``output`` (one row of a batch's, e.g. what :meth:`detect_batch`
        keeps in :attr:`last_batch_output`) that score at least ``min_score``, decoded as :meth:`candidates` decodes
        :meth:`detect`'s kept output. ``offset``: (column, row) input px added to the box centres in float64 before
        decoding, as :meth:`decode_dense_batch`'s ``offsets`` (the crop origin of an output computed on a crop of
        the network input; dense head only)."""
        _check_min_score(min_score)
        out = output
        if offset is not None:
            if self.box_format != "cxcywh_input_px_dense":
                raise DetectorError(f"candidates_from: an offset needs the dense head, {self.kind} has "
                                    f"{self.box_format}. Fix: pass offset=None for a full-frame output")
            out = np.array(output, dtype=np.float64)
            out[0] += float(offset[0])
            out[1] += float(offset[1])
        return self._decode(out, float(min_score))[0]

    def detect_batch(self, images: np.ndarray | Sequence[np.ndarray]) -> list[DetectionResult]:
        """Detect in a (B, H, W, 3) uint8 batch; timings are the batch's per-frame averages."""
        if isinstance(images, (list, tuple)):
            images = np.stack(images) if len(images) else np.zeros((0, 1, 1, 3), np.uint8)
        self._check_images(images, batched=True)
        b = images.shape[0]
        t0 = time.perf_counter()
        # the same per-frame arithmetic in chunks of PRE_CHUNK frames: a large batch's float temporaries leave the cache
        x = (self.geometry.to_input(images) if b <= PRE_CHUNK else
             np.concatenate([self.geometry.to_input(images[k:k + PRE_CHUNK]) for k in range(0, b, PRE_CHUNK)]))
        t1 = time.perf_counter()
        out = self._run(x)
        t2 = time.perf_counter()
        self.last_batch_output = out  # the batch's network output, for candidates_from (the in-gate score)
        if self.box_format == "cxcywh_input_px_dense" and b > 1:
            decoded = self.decode_dense_batch(out)  # = _decode of each frame (tests/perception/test_decode_batch.py)
        else:
            decoded = [self._decode(out[i]) for i in range(b)]
        t3 = time.perf_counter()
        tm = {"pre": (t1 - t0) * 1e3 / b, "infer": (t2 - t1) * 1e3 / b, "post": (t3 - t2) * 1e3 / b}
        results = []
        for det, n_off in decoded:
            self._count(det, n_off)
            results.append(DetectionResult(det, dict(tm), n_off))
        return results


def _check_min_score(min_score) -> None:
    if not is_score(min_score, low_open=True):
        raise DetectorError(f"min_score must be in (0, 1], got {min_score!r}. Fix: give a score such as 0.3")


def load_detector(kind: str, *, model_path: str | os.PathLike | None = None, threads: int = 1,
                  conf_threshold: float | None = None, box_fusion: bool | None = None,
                  phase_correction: bool = True) -> OnnxDetector:
    """Load a detector: ``kind`` is "yolo" or "rtdetr"; ``model_path`` defaults to the shipped model.

    ``threads``: onnxruntime intra-op threads. ``conf_threshold``: boxes scoring below it are dropped;
    default: the threshold calibrated on robot-free frames for this model file (stored next to it in
    ``score_thresholds.json``, see :mod:`sourceseek.perception.calibration`), 0.25 for an uncalibrated file.
    ``box_fusion``: YOLO dense head only — fuse overlapping candidate boxes (default: the model's
    metadata, on for the shipped YOLO; off reproduces ultralytics' eager boxes exactly).
    ``phase_correction``: apply the model's sub-pixel phase correction, where it has one (default on; off gives
    the network's boxes with the constant centre correction only, :mod:`sourceseek.perception.subpixel`).
    """
    if kind not in DETECTOR_KINDS:
        raise DetectorError(f"detector kind {kind!r} is unknown. Fix: use one of {', '.join(DETECTOR_KINDS)}")
    path = Path(model_path) if model_path is not None else default_model_path(kind)
    if conf_threshold is None:
        from sourceseek.perception.thresholds import UNCALIBRATED_THRESHOLD, stored_threshold

        conf_threshold = stored_threshold(path) if path.is_file() else None
        if conf_threshold is None:
            conf_threshold = UNCALIBRATED_THRESHOLD
    return OnnxDetector(path, kind=kind, threads=threads, conf_threshold=conf_threshold, box_fusion=box_fusion,
                        phase_correction=phase_correction)


def model_card_metadata(path: str | os.PathLike) -> dict:
    """The sourceseek metadata of an ONNX model as a dict (``train_info`` parsed from JSON)."""
    det = OnnxDetector(path)
    meta = dict(det.metadata)
    if "train_info" in meta:
        try:
            meta["train_info"] = json.loads(meta["train_info"])
        except ValueError:
            pass
    return meta
