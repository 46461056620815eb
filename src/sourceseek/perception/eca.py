"""The Environmental Complexity Adapter (ECA), runtime: a small VGG-style CNN that picks a detector per frame.

The ECA maps a camera frame to the adapter vector a = (1, 0) (YOLOv10, the fast detector) or
a = (0, 1) (RT-DETR, the robust one). It is a stack of 3x3 convolutions with ReLU and 2x2 max
pooling, a global average pool and one linear layer giving two logits; softmax gives
``p_rtdetr`` and the frame goes to RT-DETR when ``p_rtdetr >= threshold``.

**Inputs.** The CNN sees the frame at map resolution; with ``EcaArch.stats`` it also gets six
complexity measures computed from the frame inside the graph (log of: luminance mean and std,
mean absolute horizontal/vertical gradient and Laplacian at camera resolution, the Laplacian at map
resolution): noise raises the camera-resolution Laplacian, blur lowers it, low light lowers the
mean and std. They are standardised with the training set's mean and std (stored in the graph).

**Runtime.** Inference runs the exported ONNX graph with onnxruntime, no torch. The graph takes
the raw uint8 frame (N, H, W, 3) and does the rest itself (the Python side only adds a batch axis):
the decimation (``EcaArch.stride``: every stride-th row and column, on the uint8 frame, before anything
else; the default since 2026-12-20 evening, :func:`default_eca_arch`, decimates a scale-2 frame x4 to
30 x 50), the cast, the /255 scaling and, with ``pool`` > 1, an average-pool downscale. With stride
> 1 the two camera-resolution measures (horizontal gradient and Laplacian) are taken on every
stride-th row at full horizontal resolution, so noise and blur at the camera's pixel scale stay visible
at a quarter of the rows' cost.

This module is the runtime half: the architecture (:class:`EcaArch`, and :func:`build_torch_eca`, the
torch network with the in-graph complexity measures, torch imported only inside it), the served
model (:class:`EcaModel`, :func:`load_eca`). It imports nothing from ``sourceseek.world``. The
offline half (the benefit-against-cost labels, the training frames, training, ONNX export and the
model card) is :mod:`sourceseek.perception.eca_training`.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Mapping

import numpy as np

from sourceseek.config import DETECTOR_KINDS
from sourceseek.errors import SourceseekError

__all__ = [
    "ECA_CLASSES",
    "N_FRAME_STATS",
    "EcaError",
    "EcaArch",
    "EcaModel",
    "build_torch_eca",
    "default_eca_arch",
    "load_eca",
    "default_eca_path",
]

ECA_CLASSES: tuple[str, str] = DETECTOR_KINDS
"""Index 0 of the adapter vector is YOLOv10, index 1 RT-DETR."""

_REBUILD_HINT = "rebuild it with `sourceseek train eca --out DIR` (needs the [train] extra) and copy DIR/eca.onnx"


class EcaError(SourceseekError, ValueError):
    """A bad ECA model file, frame or training setting. The message says how to fix it."""


# --------------------------------------------------------------------------- architecture


N_FRAME_STATS = 6
"""Complexity measures the ECA computes from the frame (see the module docstring)."""


@dataclass(frozen=True)
class EcaArch:
    """ECA architecture. frame_hw: the camera frame (H, W) it takes (px of the rendered image);
    pool: average-pool factor applied first (frame px per ECA px; 2 maps a scale-2 frame to map
    resolution); widths: output channels of the 3x3 conv stages, each followed by 2x2 max pooling
    except the last (which is followed by a global average pool); convs_per_stage: 3x3 convs per stage;
    stats: also feed the six frame complexity measures to the head; hidden: width of a hidden layer
    of the head (0: a single linear layer); stride: decimation of the uint8 frame before anything else
    (every ``stride``-th row and column; 1: none, the graph of the ECAs shipped before 2026-12-20 evening),
    applied before ``pool``: the float conversion, the convolutions and four of the six complexity measures
    then run on ``stride**2`` times fewer pixels, and the two camera-resolution measures (mean |horizontal
    gradient| and |horizontal Laplacian|) on every ``stride``-th row only, at full horizontal resolution, so
    that noise and blur at the camera's pixel scale stay visible."""

    frame_hw: tuple[int, int] = (120, 200)
    pool: int = 2
    widths: tuple[int, ...] = (8, 16, 32, 32)
    convs_per_stage: tuple[int, ...] = (1, 1, 1, 1)
    stats: bool = True
    hidden: int = 32
    stride: int = 1

    def __post_init__(self):
        fh = tuple(int(v) for v in self.frame_hw)
        if len(fh) != 2 or min(fh) <= 0:
            raise EcaError(f"EcaArch.frame_hw: expected (H, W) > 0, got {self.frame_hw!r}")
        object.__setattr__(self, "frame_hw", fh)
        object.__setattr__(self, "widths", tuple(int(w) for w in self.widths))
        object.__setattr__(self, "convs_per_stage", tuple(int(c) for c in self.convs_per_stage))
        if len(self.widths) != len(self.convs_per_stage) or not self.widths:
            raise EcaError("EcaArch: widths and convs_per_stage must be non-empty and of equal length")
        if isinstance(self.stride, bool) or int(self.stride) < 1 or fh[0] % int(self.stride) or fh[1] % int(self.stride):
            raise EcaError(f"EcaArch.stride: {self.stride!r} must be an integer >= 1 that divides the frame size {fh}. "
                           f"Fix: e.g. 1, 2 or 4 for a (120, 200) frame")
        object.__setattr__(self, "stride", int(self.stride))
        sh = (fh[0] // self.stride, fh[1] // self.stride)
        if int(self.pool) < 1 or sh[0] % int(self.pool) or sh[1] % int(self.pool):
            raise EcaError(f"EcaArch.pool: {self.pool!r} must be >= 1 and divide the frame size {sh}"
                           + (f" (after stride {self.stride})" if self.stride > 1 else ""))
        object.__setattr__(self, "pool", int(self.pool))
        if int(self.hidden) < 0:
            raise EcaError(f"EcaArch.hidden: must be >= 0, got {self.hidden!r}")
        object.__setattr__(self, "hidden", int(self.hidden))
        object.__setattr__(self, "stats", bool(self.stats))

    def to_dict(self) -> dict[str, Any]:
        return {"frame_hw": list(self.frame_hw), "pool": self.pool, "widths": list(self.widths),
                "convs_per_stage": list(self.convs_per_stage), "stats": self.stats, "hidden": self.hidden,
                "stride": self.stride}

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> "EcaArch":
        # files written before the stats/hidden head have neither key
        return cls(frame_hw=tuple(d["frame_hw"]), pool=int(d["pool"]), widths=tuple(d["widths"]),
                   convs_per_stage=tuple(d["convs_per_stage"]), stats=bool(d.get("stats", False)),
                   hidden=int(d.get("hidden", 0)), stride=int(d.get("stride", 1)))

    @property
    def cnn_hw(self) -> tuple[int, int]:
        """(H, W) of the image the convolutions see: the frame after ``stride`` and ``pool``."""
        d = self.stride * self.pool
        return self.frame_hw[0] // d, self.frame_hw[1] // d

    @property
    def head_inputs(self) -> int:
        return self.widths[-1] + (N_FRAME_STATS if self.stats else 0)

    def count_params(self) -> int:
        n, c = 0, 3
        for w, k in zip(self.widths, self.convs_per_stage):
            for _ in range(k):
                n += c * w * 9 + w
                c = w
        f = self.head_inputs
        if self.hidden:
            return n + f * self.hidden + self.hidden + self.hidden * 2 + 2
        return n + f * 2 + 2

    def count_macs(self) -> int:
        """Multiply-accumulates of one forward pass (convolutions and the head)."""
        h, w_ = self.cnn_hw
        macs, c = 0, 3
        for i, (w, k) in enumerate(zip(self.widths, self.convs_per_stage)):
            for _ in range(k):
                macs += h * w_ * c * w * 9
                c = w
            if i < len(self.widths) - 1:
                h, w_ = h // 2, w_ // 2
        f = self.head_inputs
        return macs + (f * self.hidden + self.hidden * 2 if self.hidden else f * 2)


def default_eca_arch(frame_hw: tuple[int, int], render_scale: float) -> EcaArch:
    """The architecture ``sourceseek train eca`` uses for frames of ``frame_hw`` (H, W) rendered at
    ``render_scale`` render px per map px: the uint8 frame decimated to half map resolution (``stride`` =
    2 x scale, e.g. 120 x 200 -> 30 x 50 at scale 2), three conv stages of widths 8, 16, 32, the six
    complexity measures and a hidden layer of 32. Measured 2026-12-20 (onnxruntime, 1 thread, this 2-core
    CPU, load ~3): ~0.07-0.1 ms per frame against 0.36-0.48 ms for the stride-1 graph of 4 stages at map
    resolution shipped before (benchmarks/RESULTS.md, "perception, session 5")."""
    s = max(1, int(round(2 * float(render_scale))))
    while s > 1 and (frame_hw[0] % s or frame_hw[1] % s):
        s -= 1
    return EcaArch(frame_hw=tuple(frame_hw), pool=1, stride=s, widths=(8, 16, 32), convs_per_stage=(1, 1, 1))


def build_torch_eca(arch: EcaArch = EcaArch()):
    """The torch module (needs the [train] extra). Input: uint8 or float (N, H, W, 3) frames in [0, 255].
    ``stats_mean``/``stats_std`` (buffers) standardise the log complexity measures; set them from the
    training frames (:func:`frame_stats`) before training."""
    import torch
    from torch import nn

    def luminance(x):  # (N, 3, H, W) -> (N, 1, H, W)
        return 0.299 * x[:, 0:1] + 0.587 * x[:, 1:2] + 0.114 * x[:, 2:3]

    def lap(z):
        c = z[..., 1:-1, 1:-1]
        return (4 * c - z[..., :-2, 1:-1] - z[..., 2:, 1:-1] - z[..., 1:-1, :-2] - z[..., 1:-1, 2:]).abs().mean(
            dim=(1, 2, 3))

    def mean_std(lum):
        mean = lum.mean(dim=(1, 2, 3))
        return mean, (lum - mean[:, None, None, None]).pow(2).mean(dim=(1, 2, 3)).clamp_min(1e-12).sqrt()

    def grad(lum, axis):
        d = lum[..., :, 1:] - lum[..., :, :-1] if axis == "x" else lum[..., 1:, :] - lum[..., :-1, :]
        return d.abs().mean(dim=(1, 2, 3))

    def log_stats(x):  # stride 1: x (N, 3, H, W) in [0, 1] at camera resolution
        lum = luminance(x)
        mean, std = mean_std(lum)
        lap_cam = lap(lum)
        lap_map = lap(nn.functional.avg_pool2d(lum, arch.pool)) if arch.pool > 1 else lap_cam
        return torch.log(torch.stack([mean, std, grad(lum, "x"), grad(lum, "y"), lap_cam, lap_map], dim=1) + 1e-3)

    def log_stats_strided(rows, x):
        """stride > 1. rows: (N, 3, H/stride, W) every stride-th row at full horizontal resolution; x: the
        decimated frame (N, 3, H/stride, W/stride); both in [0, 1]."""
        lr, lum = luminance(rows), luminance(x)
        mean, std = mean_std(lum)
        lap_x = (2 * lr[..., 1:-1] - lr[..., :-2] - lr[..., 2:]).abs().mean(dim=(1, 2, 3))
        return torch.log(torch.stack([mean, std, grad(lr, "x"), grad(lum, "y"), lap_x, lap(lum)], dim=1) + 1e-3)

    def to_float(frames):  # (N, H, W, 3) uint8 or float in [0, 255] -> (N, 3, H, W) in [0, 1]
        return frames.permute(0, 3, 1, 2).to(torch.float32) * (1.0 / 255.0)

    class EcaNet(nn.Module):
        def __init__(self, arch: EcaArch):
            super().__init__()
            self.arch = arch
            layers: list[nn.Module] = []
            c = 3
            for i, (w, k) in enumerate(zip(arch.widths, arch.convs_per_stage)):
                for _ in range(k):
                    layers += [nn.Conv2d(c, w, 3, padding=1), nn.ReLU(inplace=True)]
                    c = w
                if i < len(arch.widths) - 1:
                    layers.append(nn.MaxPool2d(2))
            self.features = nn.Sequential(*layers)
            f = arch.head_inputs
            self.head = (nn.Sequential(nn.Linear(f, arch.hidden), nn.ReLU(inplace=True), nn.Linear(arch.hidden, 2))
                         if arch.hidden else nn.Linear(f, 2))
            self.register_buffer("stats_mean", torch.zeros(N_FRAME_STATS))
            self.register_buffer("stats_std", torch.ones(N_FRAME_STATS))

        def _inputs(self, frames):
            """(the CNN's input, the raw log complexity measures or None)."""
            s = self.arch.stride
            if s == 1:
                x_full = to_float(frames)
                st = log_stats(x_full) if self.arch.stats else None
            else:  # decimate the uint8 frame first: every later op runs on fewer pixels
                rows = frames[:, ::s]
                x_full = to_float(rows[:, :, ::s])
                st = log_stats_strided(to_float(rows), x_full) if self.arch.stats else None
            x = nn.functional.avg_pool2d(x_full, self.arch.pool) if self.arch.pool > 1 else x_full
            return x, st

        def frame_stats(self, frames):
            return self._inputs(frames)[1]

        def forward(self, frames):
            x, st = self._inputs(frames)
            x = self.features(x)
            x = x.mean(dim=(2, 3))
            if self.arch.stats:
                z = (st - self.stats_mean) / self.stats_std
                x = torch.cat([x, z], dim=1)
            return self.head(x)  # logits; softmax is applied in the exported graph

    return EcaNet(arch)


# --------------------------------------------------------------------------- runtime (onnxruntime)


def default_eca_path() -> Path:
    """The shipped ECA: ``sourceseek/perception/models/eca.onnx``."""
    return Path(__file__).resolve().parent / "models" / "eca.onnx"


TRACKED_ECA = "tracked"
"""The ECA variant trained on the detectors' errors under the loop's in-gate rule (the robust loop's default
where it uses the in-gate score: :attr:`sourceseek.closedloop.LoopOptions.eca_choice`)."""
ECA_VARIANTS: dict[str, str] = {"shipped": "eca.onnx", TRACKED_ECA: "eca_tracked.onnx"}
"""The ECA files shipped in ``sourceseek/perception/models/``, by name: ``shipped`` (the default; labels from each
frame's error alone, prior-free) and ``tracked`` (labels from the errors under the closed loop's in-gate rule,
``OracleRule.tracked_score`` 0.5: for a loop run with ``--gate-score``; its card ``eca_tracked.md``)."""


def eca_variant_path(name: str) -> Path:
    """The shipped ECA file of variant ``name`` (:data:`ECA_VARIANTS`)."""
    if name not in ECA_VARIANTS:
        raise EcaError(f"unknown ECA {name!r}. Fix: use one of {', '.join(ECA_VARIANTS)}, or the path of an "
                       f"eca.onnx file")
    return default_eca_path().with_name(ECA_VARIANTS[name])


def check_eca_threshold(value, what: str = "threshold") -> float:
    """The ECA's decision threshold on p_rtdetr as a float (a frame goes to RT-DETR where p_rtdetr >= it: 0 sends
    every frame there, anything above 1 none); NaN (which sent none without a word), inf, a bool or text is an
    :class:`EcaError` naming ``what``."""
    try:
        v = float(value)
    except (TypeError, ValueError):
        v = float("nan")
    if isinstance(value, bool) or not math.isfinite(v):
        raise EcaError(f"ECA: {what} must be a finite number (frames with p_rtdetr >= it go to RT-DETR), got "
                       f"{value!r}. Fix: leave it out for the ECA's stored threshold, or give e.g. 0.5 (0: every "
                       f"frame to RT-DETR, 1.01: none)")
    return v


class EcaModel:
    """The ECA served with onnxruntime (no torch). ``prob_rtdetr(frame)`` is the softmax output
    for RT-DETR; ``choose(frame)`` applies the threshold stored in the model file."""

    def __init__(self, path: str | Path, *, threads: int = 1, threshold: float | None = None):
        import onnxruntime as ort

        self.path = Path(path)
        if not self.path.is_file():
            raise EcaError(f"ECA model file not found: {self.path}. Fix: {_REBUILD_HINT}")
        from sourceseek.perception.detectors import cpu_session_options

        opts = cpu_session_options(threads)
        try:
            self._session = ort.InferenceSession(str(self.path), sess_options=opts,
                                                 providers=["CPUExecutionProvider"])
        except Exception as exc:  # onnxruntime raises its own exception types
            raise EcaError(f"ECA model file {self.path} is not a loadable ONNX model ({exc}). "
                           f"Fix: {_REBUILD_HINT}") from None
        meta = self._session.get_modelmeta().custom_metadata_map
        if "sourceseek_eca" not in meta:
            raise EcaError(f"{self.path} is an ONNX file but not a sourceseek ECA (no 'sourceseek_eca' metadata). "
                           f"Fix: {_REBUILD_HINT}")
        info = json.loads(meta["sourceseek_eca"])
        self.info: dict[str, Any] = info
        self.arch = EcaArch.from_dict(info["arch"])
        self.threshold = (check_eca_threshold(info.get("threshold", 0.5), f"the threshold stored in {self.path}")
                          if threshold is None else check_eca_threshold(threshold))
        self.classes = tuple(info.get("classes", ECA_CLASSES))
        self._input_name = self._session.get_inputs()[0].name

    @property
    def input_shape(self) -> tuple[int, int, int]:
        """The frame shape (H, W, 3) this ECA was exported for."""
        return (self.arch.frame_hw[0], self.arch.frame_hw[1], 3)

    def _check(self, frames: np.ndarray) -> np.ndarray:
        frames = np.asarray(frames)
        if frames.dtype != np.uint8:
            raise EcaError(f"ECA input: expected dtype uint8, got {frames.dtype}. Fix: pass the camera frame as "
                           f"rendered (uint8 {self.input_shape})")
        if frames.shape[-3:] != self.input_shape:
            raise EcaError(f"ECA input: expected a frame of shape {self.input_shape} (H, W, 3), got "
                           f"{frames.shape[-3:]}; the model {self.path.name} was exported for that size. "
                           f"Fix: render at the matching scale, or retrain the ECA for this size")
        return frames

    def prob_rtdetr_batch(self, frames: np.ndarray) -> np.ndarray:
        """(N,) softmax probabilities of RT-DETR for uint8 frames (N, H, W, 3)."""
        frames = self._check(frames)
        if frames.ndim == 3:
            frames = frames[None]
        probs = self._session.run(None, {self._input_name: np.ascontiguousarray(frames)})[0]
        return np.asarray(probs[:, 1], dtype=float)

    def prob_rtdetr(self, frame: np.ndarray) -> float:
        """Softmax probability of RT-DETR for one uint8 frame (H, W, 3)."""
        return float(self.prob_rtdetr_batch(np.asarray(frame)[None])[0])

    def choose(self, frame: np.ndarray) -> tuple[str, float]:
        """("yolo" | "rtdetr", p_rtdetr) for one frame."""
        p = self.prob_rtdetr(frame)
        return (ECA_CLASSES[1] if p >= self.threshold else ECA_CLASSES[0]), p


def load_eca(path: str | Path | None = None, *, threads: int = 1) -> EcaModel:
    """Load the ECA ONNX model (the shipped one when ``path`` is None)."""
    return EcaModel(default_eca_path() if path is None else path, threads=threads)
