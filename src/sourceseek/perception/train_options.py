"""What a training run takes: the detectors' recipes and the options of a detector or ECA training run.

One home for every training default and check: :class:`DetectorTrainOptions` (for
:func:`sourceseek.perception.training.train_detector`), :class:`EcaTrainOptions` (for
:func:`sourceseek.perception.eca_training.train_eca`) and the per-detector :data:`RECIPES` (what a
detector option left at None falls back to). Each field is written once with its default, its unit
(in the field's ``help``) and its check; a bad value raises :class:`sourceseek.errors.ConfigError`
naming the field. ``sourceseek train`` builds these options and takes its defaults and help from them.

Offline perception, but light: standard library only (no numpy, no torch), so that the command line can
read the defaults for ``--help`` without importing the trainers.
"""

from __future__ import annotations

import dataclasses
import math
import os
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, Literal, Mapping, Union

from sourceseek.config import DETECTOR_KINDS
from sourceseek.errors import ConfigError, SourceseekError
from sourceseek.limits import check_threads

if TYPE_CHECKING:  # annotations only: the rule and the architecture live with the ECA (they import numpy)
    from sourceseek.perception.eca import EcaArch
    from sourceseek.perception.eca_training import OracleRule

__all__ = ["DetectorRecipe", "RECIPES", "RTDETR_ARCHS", "DetectorTrainOptions", "EcaTrainOptions", "TRAIN_KINDS",
           "TrainError", "TrainOptionError", "options_class", "build_options", "option_help", "rtdetr_config",
           "is_gpu_device", "default_workers"]

TRAIN_KINDS = DETECTOR_KINDS + ("eca",)


class TrainError(SourceseekError, RuntimeError):
    """Training or export cannot proceed. The message names the problem and the fix (and, where an option is
    the cause, its field). Re-exported by :mod:`sourceseek.perception.training`, where it is raised."""


class TrainOptionError(ConfigError, TrainError):
    """A training option's value that no trainer can use (an unknown RT-DETR architecture or device): a
    :class:`ConfigError` naming the field, and a :class:`TrainError`."""


# --------------------------------------------------------------------------- RT-DETR architectures

# RT-DETR architecture -> its ultralytics model config in perception/configs/. All take the same letterboxed
# 128 x 160 input (RECIPES["rtdetr"]) and train from scratch (pretrained=False: no hub weights here).
RTDETR_ARCHS: dict[str, str] = {
    "tiny": "rtdetr-tiny.yaml",  # the shipped RT-DETR-tiny: YOLOv8n-like backbone, 128-wide neck/decoder (3.6 M)
    "r18": "rtdetr-r18.yaml",  # ResNet-18-class backbone ([2, 2, 2, 2] basic blocks, 64-512), 256-wide neck
    "l": "rtdetr-l.yaml",  # ultralytics' bundled rtdetr-l (HGNetv2 backbone), nc = 1
}
DEFAULT_RTDETR_ARCH = "tiny"


def rtdetr_config(arch: str | None) -> str:
    """The model config (a file name in ``perception/configs/``) of an RT-DETR architecture (None: tiny)."""
    return RTDETR_ARCHS[_check("arch", "rtdetr_arch?", arch) or DEFAULT_RTDETR_ARCH]


def is_gpu_device(device: str) -> bool:
    """Whether a (checked) ``device`` option names a CUDA GPU."""
    return device != "cpu"


def default_workers(device: str, cpu_count: int | None = None) -> int:
    """Dataloader workers when the option is None: 0 on the CPU (the machine's cores train), min(8, cores) on a GPU."""
    return min(8, int(cpu_count or os.cpu_count() or 1)) if is_gpu_device(device) else 0


# --------------------------------------------------------------------------- detector recipes


@dataclass(frozen=True)
class DetectorRecipe:
    """How one detector is trained. ``imgsz`` is ultralytics' square training size (px);
    ``preprocess`` is how a camera image becomes the network input (see detectors.py)."""

    kind: Literal["yolo", "rtdetr"]
    config: str
    imgsz: int
    batch: int
    epochs: int
    preprocess: Literal["letterbox", "stretch"]
    boxes: Literal["xyxy_input_px", "cxcywh_normalized"]
    max_det: int = 10
    head: Literal["one2one", "one2many"] = "one2one"
    pad_rows: int = 0
    hyper: dict = field(default_factory=dict)


# Augmentations shared by both detectors: fixed sprite size, flips, mild colour jitter, small shifts.
_AUG = dict(mosaic=0.0, mixup=0.0, cutmix=0.0, copy_paste=0.0, scale=0.0, degrees=0.0, shear=0.0,
            perspective=0.0, translate=0.1, fliplr=0.5, flipud=0.5, hsv_h=0.015, hsv_s=0.5, hsv_v=0.3,
            close_mosaic=0, warmup_epochs=1.0)

RECIPES: dict[str, DetectorRecipe] = {
    # 200x120 camera image -> exactly 160x96 (x0.8, no padding): the letterbox is exact and the
    # network sees 1.6 input px per map px.
    # Head: the dense one-to-many head + our NMS, which is what ultralytics' eager predictor runs
    # for these checkpoints (their v10Detect is saved with end2end=False); "one2one" is the
    # NMS-free head (B, max_det, 6).
    # pad_rows: ultralytics trains on a square canvas, so every training image has grey rows above
    # and below it; served on the bare 96 x 160 rectangle, the model missed or mislocated robots
    # within ~4 px of the top/bottom map edge (12 of 300 frames at epoch 8). 16 grey rows each
    # side (input 128 x 160) removed all of them for +1.5 ms.
    "yolo": DetectorRecipe("yolo", "yolov10n-sourceseek.yaml", imgsz=160, batch=32, epochs=20,
                           preprocess="letterbox", boxes="xyxy_input_px", head="one2many", pad_rows=16,
                           hyper=dict(_AUG)),
    # RT-DETR gets YOLOv10's geometry: ultralytics' RTDETRDataset stretches every image to a square
    # (200x120 -> 128x128 squeezed x by 0.64 in our first model); LetterboxRTDETRTrainer trains it
    # letterboxed on the same 160 x 160 canvas as YOLOv10 and it is served on the same 128 x 160 input.
    "rtdetr": DetectorRecipe("rtdetr", "rtdetr-tiny.yaml", imgsz=160, batch=16, epochs=20,
                             preprocess="letterbox", boxes="cxcywh_normalized", pad_rows=16, hyper=dict(_AUG)),
}


# --------------------------------------------------------------------------- checks (one per kind of value)


def _opt(default: Any, help: str, check: str, **extra: Any):
    """A field with its default, its help (which states the unit) and the name of its check."""
    return field(default=default, metadata={"help": help, "check": check, **extra})


def _number(name: str, v: Any, fix: str, *, integer: bool = False) -> float | int:
    what = "an integer" if integer else "a number"
    if isinstance(v, (bool, str)):  # strict: True or "30" is not a number (the CLI converts its text first)
        raise ConfigError(name, f"expected {what}, got {v!r}", fix)
    try:
        x = float(v)
    except (TypeError, ValueError):
        raise ConfigError(name, f"expected {what}, got {v!r}", fix) from None
    if not math.isfinite(x):
        raise ConfigError(name, f"must be finite, got {v!r}", fix)
    if integer:
        if x != int(x):
            raise ConfigError(name, f"expected {what}, got {v!r}", fix)
        return int(x)
    return x


def _check(name: str, check: str, v: Any) -> Any:
    """Apply the check ``check`` to the value ``v`` of field ``name``; returns the normalised value."""
    optional = check.endswith("?")
    if optional:
        check = check[:-1]
        if v is None:
            return None
    if check == "int>=1":
        n = _number(name, v, "give a whole number >= 1", integer=True)
        if n < 1:
            raise ConfigError(name, f"must be >= 1, got {v!r}", "give a whole number >= 1")
        return n
    if check == "int>=0":
        n = _number(name, v, "give a whole number >= 0", integer=True)
        if n < 0:
            raise ConfigError(name, f"must be >= 0, got {v!r}", "give a whole number >= 0")
        return n
    if check == ">0":
        x = _number(name, v, "give a number > 0")
        if x <= 0:
            raise ConfigError(name, f"must be > 0, got {v!r}", "give a number > 0")
        return x
    if check in ("[0,1]", "(0,1)", "(0,1]", "(0,2]"):
        lo_open, hi_open = check[0] == "(", check[-1] == ")"
        hi = float(check[-2])
        span = check.replace(",", ", ")
        x = _number(name, v, f"give a number in {span}")
        if (x < 0 or (lo_open and x == 0)) or (x > hi or (hi_open and x == hi)):
            raise ConfigError(name, f"must be in {span}, got {v!r}", f"give a number in {span}")
        return x
    if check == "bool":
        if not isinstance(v, bool):
            raise ConfigError(name, f"expected true or false, got {v!r}", "give True or False")
        return v
    if check == "threads":
        _number(name, v, "give a whole number of threads >= 1", integer=True)
        return check_threads(name, v)
    if check == "imgsz":
        n = _number(name, v, "give a multiple of 32, e.g. 160 (the recipes')", integer=True)
        if n < 32 or n % 32:
            raise ConfigError(name, f"must be a multiple of 32 (the detectors' largest stride), got {v!r}",
                              "give a multiple of 32, e.g. 160 (the recipes')")
        return n
    if check == "path":
        if not isinstance(v, (str, os.PathLike)) or not str(v):
            raise ConfigError(name, f"expected a file or folder path, got {v!r}", "give a path")
        return v
    if check == "mapping":
        if not isinstance(v, Mapping) or not all(isinstance(k, str) for k in v):
            raise ConfigError(name, f"expected a mapping of ultralytics argument names to values, got {v!r}",
                              'give e.g. {"lr0": 1e-3}')
        return dict(v)
    if check == "names":
        if isinstance(v, str) or not all(isinstance(b, str) and b for b in v):
            raise ConfigError(name, f"expected a list of background names or image files, got {v!r}",
                              'give e.g. ["grassland", "ocean2"]')
        out = tuple(v)
        if not out:
            raise ConfigError(name, "is empty", "give at least one background, or leave it out for the default set")
        return out
    if check == "class_weight":
        if v in ("sqrt", "balanced"):
            return v
        fix = 'use "sqrt", "balanced" or a number > 0'
        x = _number(name, v, fix) if not isinstance(v, str) else None
        if x is None or x <= 0:
            raise ConfigError(name, f"must be \"sqrt\", \"balanced\" or a number > 0, got {v!r}", fix)
        return x
    if check == "threshold":
        if v == "auto":
            return v
        fix = 'use "auto" (chosen on the held-out frames) or a number in [0, 1], e.g. 0.5'
        x = _number(name, v, fix) if not isinstance(v, str) else None
        if x is None or not 0.0 <= x <= 1.0:
            raise ConfigError(name, f"must be \"auto\" or a number in [0, 1], got {v!r}", fix)
        return x
    if check == "rtdetr_arch":
        if v not in RTDETR_ARCHS:
            raise TrainOptionError(name, f"unknown RT-DETR architecture {v!r}",
                                   f"use one of {', '.join(RTDETR_ARCHS)} (--arch; tiny is the shipped one), "
                                   "or leave it out")
        return v
    if check == "device":
        fix = 'use "cpu", or a CUDA GPU as "0" or "cuda:0" (one GPU)'
        text = str(v).strip().lower() if isinstance(v, (str, int)) and not isinstance(v, bool) else None
        if text in ("cuda", "gpu"):
            text = "0"
        if text is not None and text.startswith("cuda:"):
            text = text[len("cuda:"):]
        if text != "cpu" and not (text is not None and text.isdigit()):
            raise TrainOptionError(name, f"unknown torch device {v!r}", fix)
        return text if text == "cpu" else str(int(text))
    if check in ("rule", "arch"):
        # checked by interface, not by class: the ECA modules import this one, so it imports neither
        cls, attrs, home = {"rule": ("OracleRule", ("margin_px", "with_extra_ms", "describe"), "eca_training"),
                            "arch": ("EcaArch", ("frame_hw", "to_dict", "count_params"), "eca")}[check]
        if not all(hasattr(v, a) for a in attrs):
            raise ConfigError(name, f"expected an {cls}, got {type(v).__name__}",
                              f"pass {cls}(...) from sourceseek.perception.{home}, or leave it out")
        return v
    raise AssertionError(f"unknown check {check!r}")  # a programming error in this module


class _Options:
    """Shared behaviour of the training options: every field checked on construction, ``replace``, the defaults."""

    def __post_init__(self):
        for f in dataclasses.fields(self):
            object.__setattr__(self, f.name, _check(f.name, f.metadata["check"], getattr(self, f.name)))

    def replace(self, **changes: Any):
        """A copy with ``changes`` (checked); a change of None keeps the current value; an unknown name
        raises :class:`ConfigError` naming it."""
        names = {f.name for f in dataclasses.fields(self)}
        bad = sorted(set(changes) - names)
        if bad:
            raise ConfigError(bad[0], f"not an option of {type(self).__name__}",
                              f"use one of {', '.join(sorted(names))}")
        return dataclasses.replace(self, **{k: v for k, v in changes.items() if v is not None})

    @classmethod
    def defaults(cls) -> dict[str, Any]:
        return {f.name: f.default for f in dataclasses.fields(cls)}


# --------------------------------------------------------------------------- detector options


@dataclass(frozen=True, kw_only=True)
class DetectorTrainOptions(_Options):
    """Options of one detector training run (:func:`~sourceseek.perception.training.train_detector`).
    ``epochs``, ``batch`` and ``imgsz`` left at None take the detector's :data:`RECIPES` value."""

    epochs: int | None = _opt(None, "epochs (None: the recipe's)", "int>=1?", recipe=True)
    time_hours: float | None = _opt(None, "wall-time cap, hours; ultralytics re-plans the epochs and the learning "
                                          "rate schedule to fit it (None: no cap)", ">0?")
    imgsz: int | None = _opt(None, "ultralytics' square training size, input px, a multiple of 32 "
                                   "(None: the recipe's)", "imgsz?", recipe=True)
    batch: int | None = _opt(None, "batch size, images (None: the recipe's)", "int>=1?", recipe=True)
    resume: bool = _opt(True, "continue an unfinished run in the output folder from its last.pt (with its "
                              "original arguments); off: refuse a folder that already holds a run", "bool")
    threads: int | None = _opt(None, "torch intra-op threads, at most the CPU cores (None: all cores)", "threads?")
    seed: int = _opt(0, "training seed (ultralytics, deterministic=True)", "int>=0")
    fraction: float = _opt(1.0, "share of the training images used, in (0, 1]", "(0,1]")
    patience: int = _opt(100, "early stopping after this many epochs without improvement (0: never)", "int>=0")
    export: bool = _opt(True, "export best.pt to ONNX with the sourceseek metadata", "bool")
    ship: bool = _opt(False, "copy the exported ONNX (and its .pt) into the package's perception/models/", "bool")
    config_dir: str | os.PathLike | None = _opt(None, "ultralytics' settings folder (None: "
                                                      "~/.cache/sourceseek/ultralytics or $YOLO_CONFIG_DIR)", "path?")
    val: bool = _opt(True, "validate on the dataset's val split after each epoch", "bool")
    hyper: Mapping[str, Any] | None = _opt(None, "extra ultralytics training arguments over the recipe's, "
                                                 'e.g. {"lr0": 1e-3}', "mapping?")
    calibrate: bool = _opt(True, "after export, measure the mean centre offset on the dataset's val split and "
                                 "store its correction in the model", "bool")
    phase_frames: int = _opt(3000, "with calibrate, frames rendered after export to fit the sub-pixel phase "
                                   "correction of the box centres (perception.subpixel; 0: none)", "int>=0")
    init_weights: str | os.PathLike | None = _opt(None, "a local ultralytics checkpoint (.pt) whose weights start a "
                                                        "fresh run (None: the random initialisation of "
                                                        "configs/*.yaml)", "path?")
    arch: str | None = _opt(None, "the RT-DETR's architecture (YOLOv10 has one): tiny (configs/rtdetr-tiny.yaml, the shipped "
                                  "one), r18 (a ResNet-18-class backbone, configs/rtdetr-r18.yaml) or l "
                                  "(ultralytics' rtdetr-l, configs/rtdetr-l.yaml); all on the same letterboxed "
                                  "input (None: tiny)", "rtdetr_arch?")
    device: str = _opt("cpu", "torch device to train on: cpu, or a CUDA GPU as 0 or cuda:0 (refused when "
                              "torch.cuda.is_available() is false)", "device")
    workers: int | None = _opt(None, "dataloader worker processes (None: 0 on the CPU, min(8, CPU cores) on a GPU)",
                               "int>=0?")


# --------------------------------------------------------------------------- ECA options


@dataclass(frozen=True, kw_only=True)
class EcaTrainOptions(_Options):
    """Options of an ECA training run (:func:`~sourceseek.perception.eca_training.train_eca`); see that
    function for what each step does with them."""

    epochs: int = _opt(30, "epochs", "int>=1")
    resume: bool = _opt(True, "reuse the cached frames, labels and checkpoint in the output folder when their "
                              "settings match", "bool")
    n_frames: int = _opt(4000, "frames to render (or, with a dataset, the most frames read from its val/test "
                               "splits)", "int>=1")
    backgrounds: tuple[str, ...] | None = _opt(None, "backgrounds to render on, cycled (None: every shipped "
                                                     "background, the paper's four twice)", "names?")
    degraded_fraction: float = _opt(0.5, "share of the frames rendered through one camera degradation, in [0, 1]",
                                    "[0,1]")
    max_level: float = _opt(2.0, "highest degradation level, in (0, 2] (1 = the mild preset's value, 2 = harsh)",
                            "(0,2]")
    occlusion_fraction: float = _opt(0.0, "share of the frames with occlusion bubbles, in [0, 1] (0: as in the "
                                          "paper, occlusions are test-time only)", "[0,1]")
    val_fraction: float = _opt(0.25, "share of the frames held out for the threshold and the metrics, in (0, 1)",
                               "(0,1)")
    rule: "OracleRule | None" = _opt(None, "the label rule (None: OracleRule(), with RT-DETR's extra ms per frame "
                                           "measured while labelling)", "rule?")
    arch: "EcaArch | None" = _opt(None, "the ECA architecture (None: perception.eca.default_eca_arch for the detectors' frame size and "
                                        "render scale)", "arch?")
    models_dir: str | os.PathLike | None = _opt(None, "folder with the detectors (yolo.onnx, rtdetr.onnx) that make "
                                                      "the labels (None: the shipped ones)", "path?")
    threads: int = _opt(1, "torch and onnxruntime threads, at most the CPU cores", "threads")
    batch_size: int = _opt(64, "batch size, frames", "int>=1")
    lr: float = _opt(3e-3, "peak AdamW learning rate (cosine decay to 0)", ">0")
    class_weight: Union[str, float] = _opt("sqrt", 'loss weight of the RT-DETR class: "sqrt" (sqrt of the inverse '
                                                   'class frequency, capped at 10), "balanced" (inverse frequency, '
                                                   "capped at 20) or a number > 0", "class_weight")
    threshold: Union[str, float] = _opt("auto", 'decision threshold on p_rtdetr stored in the model: "auto" (the '
                                                "one minimising the rule's cost on the held-out frames) or a number "
                                                "in [0, 1]", "threshold")
    seed: int = _opt(0, "seed of the frames (plus ECA_RENDER_SEED_OFFSET), the split and the training", "int>=0")
    max_steps: int | None = _opt(None, "cap on the optimiser steps (None: no cap; smoke tests)", "int>=1?")
    time_hours: float | None = _opt(None, "wall-time cap of the epoch loop, hours, checked after each epoch "
                                          "(None: no cap)", ">0?")
    ship: bool = _opt(False, "copy eca.onnx and eca.md into the package's perception/models/", "bool")


# --------------------------------------------------------------------------- building options


def options_class(kind: str):
    """The options class of a training ``kind`` ("yolo" | "rtdetr" | "eca")."""
    if kind not in TRAIN_KINDS:
        raise ConfigError("kind", f"unknown model kind {kind!r}", f"use one of {', '.join(TRAIN_KINDS)}")
    return EcaTrainOptions if kind == "eca" else DetectorTrainOptions


def build_options(kind: str, options=None, **keywords: Any):
    """``options`` (default: the kind's defaults) with ``keywords`` on top (a keyword of None keeps the
    value): the one path from keyword arguments to the options dataclass."""
    cls = options_class(kind)
    if options is None:
        options = cls()
    elif not isinstance(options, cls):
        raise ConfigError("options", f"{type(options).__name__} given for {kind}",
                          f"pass {cls.__name__}(...) for {kind}")
    return options.replace(**keywords) if keywords else options


def option_help(cls, name: str) -> str:
    """The help of field ``name`` of ``cls`` with its default (where None is the default, the help says what
    None means; for a recipe field, each recipe's value): the command line's help text."""
    f = {f.name: f for f in dataclasses.fields(cls)}[name]
    text = f.metadata["help"]
    if f.metadata.get("recipe"):
        text += " = " + ", ".join(f"{k} {getattr(r, name)}" for k, r in RECIPES.items())
    return text if f.default is None else f"{text}; default {_show(f.default)}"


def _show(v: Any) -> str:
    if isinstance(v, bool):
        return "on" if v else "off"
    if isinstance(v, float):
        return f"{v:g}"
    return str(v)
