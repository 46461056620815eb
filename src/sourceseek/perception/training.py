"""Training and ONNX export of the detectors (YOLOv10n, RT-DETR-tiny) with ultralytics, offline.

Needs the ``[train]`` extra (torch, ultralytics, onnx, onnxslim). The runtime path
(:mod:`sourceseek.perception.detectors`) never imports this module.

Entry point :func:`train` dispatches ``"yolo" | "rtdetr" | "eca"`` (the ECA lives in
:mod:`sourceseek.perception.eca_training`). For the detectors it

1. configures ultralytics for offline use (:func:`configure_ultralytics`: ``YOLO_OFFLINE``,
   ``YOLO_AUTOINSTALL=False``, our own ``YOLO_CONFIG_DIR``, a local font so the Arial check
   never touches the network, ``sync=False``);
2. builds the model from our ``configs/*.yaml`` (RT-DETR: the ``arch`` option picks tiny, r18 or l,
   :data:`~sourceseek.perception.train_options.RTDETR_ARCHS`) with ``pretrained=False`` (no ``*.pt`` name
   is ever passed unless it is a local checkpoint), ``plots=False``, ``amp=False``, on the CPU by default
   (``device``: a CUDA GPU where torch sees one, :func:`check_device`);
3. trains, or resumes from ``<out>/<kind>/weights/last.pt`` when it exists (``resume=True``);
4. exports ``best.pt`` to ONNX (:func:`export_onnx`) with the sourceseek metadata the
   torch-free detector needs, and with ``ship=True`` copies it to ``perception/models/``.

Augmentation keeps the sprite size fixed (``scale=0``, no mosaic/mixup, no rotation): the
box centre is the position estimate, and the test images always show the same sprite.
Flips (both axes) are valid: the sprite is point-symmetric and the scene is top-down.
"""

from __future__ import annotations

from sourceseek.errors import ConfigError

import dataclasses
import json
import math
import os
import platform
import shutil
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from sourceseek.io import atomic_write_text, atomic_write_with, md_cell
from sourceseek.perception.detectors import (
    DETECTOR_KINDS,
    FORMAT_VERSION,
    METADATA_PREFIX,
    MODELS_DIR,
    DetectorGeometry,
)
from sourceseek.perception.train_options import (
    DEFAULT_RTDETR_ARCH,
    RECIPES,
    RTDETR_ARCHS,
    TRAIN_KINDS,
    DetectorTrainOptions,
    TrainError,
    build_options,
    default_workers,
    is_gpu_device,
    rtdetr_config,
)

__all__ = [
    "TrainError",
    "TrainOutcome",
    "DetectorTrainOptions",
    "configure_ultralytics",
    "train",
    "train_detector",
    "export_onnx",
    "network_input_hw",
    "dataset_geometry",
    "CONFIGS_DIR",
]

CONFIGS_DIR = Path(__file__).resolve().parent / "configs"


@dataclass(frozen=True)
class TrainOutcome:
    """What a detector training run produced. Paths are absolute; ``wall_s`` sums all sessions."""

    kind: str
    run_dir: Path
    weights: Path
    onnx: Path | None
    shipped: Path | None
    epochs_done: int
    wall_s: float
    info: dict


# --------------------------------------------------------------------------- ultralytics setup


def _default_config_dir() -> Path:
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / "sourceseek" / "ultralytics"


def configure_ultralytics(config_dir: str | os.PathLike | None = None) -> Path:
    """Make ultralytics work offline and keep its state in ``config_dir``. Call before importing it.

    Sets ``YOLO_OFFLINE=1``, ``YOLO_AUTOINSTALL=False``, ``YOLO_CONFIG_DIR`` (default
    ``~/.cache/sourceseek/ultralytics`` unless already set), places a local TrueType font as
    ``Ultralytics/Arial.ttf`` (ultralytics' font check otherwise tries a download), and turns
    off sync/telemetry. Returns the config dir.
    """
    if config_dir is None:
        config_dir = os.environ.get("YOLO_CONFIG_DIR") or _default_config_dir()
    cfg = Path(config_dir).resolve()
    (cfg / "Ultralytics").mkdir(parents=True, exist_ok=True)
    # If ultralytics was imported already, it read its settings from the YOLO_CONFIG_DIR of that
    # moment; the font goes to both places so the font check stays offline either way.
    os.environ["YOLO_OFFLINE"] = "1"
    os.environ["YOLO_AUTOINSTALL"] = "False"
    os.environ.setdefault("YOLO_CONFIG_DIR", str(cfg))
    for folder in {cfg, Path(os.environ["YOLO_CONFIG_DIR"])}:
        font_dir = folder / "Ultralytics"
        font_dir.mkdir(parents=True, exist_ok=True)
        for name in ("Arial.ttf", "Arial.Unicode.ttf"):
            target = font_dir / name
            if not target.exists():
                src = _local_font()
                if src is not None:
                    shutil.copyfile(src, target)
    from ultralytics.utils import SETTINGS

    wanted = {"sync": False, "tensorboard": False, "wandb": False, "mlflow": False, "clearml": False,
              "comet": False, "dvc": False, "neptune": False, "raytune": False, "hub": False}
    SETTINGS.update({k: v for k, v in wanted.items() if k in SETTINGS})
    return cfg


def _local_font() -> Path | None:
    try:
        import matplotlib

        p = Path(matplotlib.get_data_path()) / "fonts" / "ttf" / "DejaVuSans.ttf"
        if p.is_file():
            return p
    except Exception:
        pass
    for cand in Path("/usr/share/fonts").rglob("*.ttf") if Path("/usr/share/fonts").is_dir() else []:
        return cand
    return None


# --------------------------------------------------------------------------- dataset geometry


def _data_yaml(data: str | os.PathLike) -> Path:
    p = Path(data)
    if p.is_dir():
        p = p / "data.yaml"
    if not p.is_file():
        raise TrainError(f"dataset {data}: no data.yaml found. Fix: make one with "
                         f"`sourceseek dataset --out DIR ...` and pass --data DIR")
    return p.resolve()


def _read_yaml(path: Path) -> dict:
    import yaml  # ultralytics depends on PyYAML

    with open(path) as fh:
        return yaml.safe_load(fh) or {}


def dataset_geometry(data: str | os.PathLike) -> dict:
    """Camera image (H, W), render scale and map size of a YOLO dataset made by sourceseek.

    Read from ``data.yaml`` keys ``render_scale``/``scale`` and ``map_size_px`` when the exporter
    wrote them, else inferred from the first training image and the paper's 100 x 60 px map.
    """
    from PIL import Image

    path = _data_yaml(data)
    y = _read_yaml(path)
    root = Path(y.get("path") or path.parent)
    if not root.is_absolute():
        root = (path.parent / root).resolve()
    train = y.get("train")
    if train is None:
        raise TrainError(f"{path}: no 'train' entry. Fix: regenerate the dataset with `sourceseek dataset`")
    train_dir = root / train
    imgs = sorted(p for p in train_dir.rglob("*") if p.suffix.lower() in (".png", ".jpg", ".jpeg", ".bmp"))
    if not imgs:
        raise TrainError(f"{train_dir}: no training images. Fix: regenerate the dataset with `sourceseek dataset`")
    with Image.open(imgs[0]) as im:
        w, h = im.size
    scale = y.get("render_scale", y.get("scale"))
    map_wh = y.get("map_size_px")
    if map_wh is None:
        map_wh = (100.0, 60.0)
    if scale is None:
        scale = w / float(map_wh[0])
    if abs(scale - round(scale)) > 1e-9 or abs(h - float(map_wh[1]) * round(scale)) > 1e-6:
        raise TrainError(f"{path}: images are {w}x{h} px, which is not a {map_wh[0]:g}x{map_wh[1]:g} px map at an "
                         f"integer render scale. Fix: export the dataset with Camera scale 1, 2, 3, ...")
    return {"image_hw": (int(h), int(w)), "render_scale": int(round(scale)), "map_size_px": tuple(map_wh),
            "n_train_images": len(imgs), "data_yaml": str(path)}


def network_input_hw(kind: str, image_hw: tuple[int, int], imgsz: int, stride: int = 32,
                     pad_rows: int | None = None) -> tuple[int, int]:
    """Network input (H, W) for a camera image: YOLO letterboxes the long side to ``imgsz``, adds
    ``pad_rows`` grey rows above and below (default: the recipe's) and pads to a multiple of
    ``stride`` (ultralytics' rectangular inference); RT-DETR is ``imgsz`` square."""
    recipe = RECIPES[kind]
    if recipe.preprocess == "stretch":
        return (int(imgsz), int(imgsz))
    pad = recipe.pad_rows if pad_rows is None else int(pad_rows)
    h, w = image_hw
    r = min(imgsz / h, imgsz / w)
    rh, rw = max(round(h * r), 1), max(round(w * r), 1)
    return (int(math.ceil((rh + 2 * pad) / stride) * stride), int(math.ceil(rw / stride) * stride))


# --------------------------------------------------------------------------- training


def train(kind: str, *, data: str | os.PathLike | None = None, out: str | os.PathLike, options=None,
          **keywords: Any):
    """Train ``kind`` ("yolo" | "rtdetr" | "eca") into ``out``, from the dataset ``data`` (required for the
    detectors; for the ECA optional, see :func:`~sourceseek.perception.eca_training.train_eca`).

    ``options``: :class:`~sourceseek.perception.train_options.DetectorTrainOptions` for a detector,
    :class:`~sourceseek.perception.train_options.EcaTrainOptions` for the ECA (default: their defaults);
    ``keywords`` are set on top of them, e.g. ``train("yolo", data=D, out=O, epochs=1)``. Each trainer owns
    its own options; a keyword the kind does not take raises :class:`~sourceseek.errors.ConfigError`.
    """
    if kind not in TRAIN_KINDS:
        raise TrainError(f"unknown model kind {kind!r}. Fix: use one of {', '.join(TRAIN_KINDS)}")
    if kind == "eca":
        from sourceseek.perception.eca_training import train_eca

        return train_eca(data, out=out, options=options, **keywords)
    return train_detector(kind, data=data, out=out, options=options, **keywords)


def _state_path(run_dir: Path) -> Path:
    return run_dir / "sourceseek_train.json"


def _load_state(run_dir: Path) -> dict:
    p = _state_path(run_dir)
    if p.is_file():
        try:
            return json.loads(p.read_text())
        except ValueError:
            return {}
    return {}


def _write_json_atomic(path: Path, obj: dict) -> None:
    atomic_write_text(path, json.dumps(obj, indent=2, default=str))


def _checkpoint_finished(last: Path) -> tuple[bool, int]:
    """(finished, epochs done) of an ultralytics checkpoint."""
    import torch

    ck = torch.load(last, map_location="cpu", weights_only=False)
    epoch = int(ck.get("epoch", -1))
    if epoch == -1 or ck.get("optimizer") is None:
        args = ck.get("train_args") or {}
        return True, int(args.get("epochs", 0))
    return False, epoch + 1


def small_box_prior(model, *, decay_per_bin: float = 1.0) -> int:
    """Re-initialise the DFL box-regression biases of a YOLO head so that untrained boxes are small.

    ultralytics initialises every distribution bin equally (bias 2.0), so an untrained YOLO
    predicts boxes 15 strides wide (120 px at stride 8). Our robot's label box is 8 x 5 input
    px: the initial IoU is ~0.003, and the task-aligned assigner's target score
    ``s^0.5 * IoU^6 / (max + 1e-9)`` underflows to ~1e-10, so the box loss never starts (we
    measured box_loss ~1e-10 for epochs). Logits ``-k * decay_per_bin`` for bin k give an
    expected distance of ~0.6 bins per side (a box about one stride wide), which the assigner
    can bootstrap from. Returns the number of conv layers changed (0 for non-YOLO heads).
    """
    import torch

    head = model.model[-1] if hasattr(model, "model") else None
    reg_max = int(getattr(head, "reg_max", 0) or 0)
    if head is None or reg_max <= 1:
        return 0
    prior = -decay_per_bin * torch.arange(reg_max, dtype=torch.float32)
    changed = 0
    for name in ("cv2", "one2one_cv2"):
        branch = getattr(head, name, None)
        if branch is None:
            continue
        for seq in branch:
            conv = seq[-1]
            if getattr(conv, "bias", None) is not None and conv.bias.numel() == 4 * reg_max:
                with torch.no_grad():
                    conv.bias.copy_(prior.repeat(4).to(conv.bias))
                changed += 1
    return changed


def _apply_small_box_prior(trainer) -> None:
    """ultralytics callback (on_pretrain_routine_end): fresh runs only, model and its EMA."""
    if getattr(trainer, "start_epoch", 0) > 0 or trainer.args.resume:
        return
    n = small_box_prior(trainer.model)
    if getattr(trainer, "ema", None) is not None:
        small_box_prior(trainer.ema.ema)
    if n:
        print(f"sourceseek: small-box DFL prior set on {n} box-regression layers", flush=True)


def letterbox_rtdetr_dataset_class():
    """ultralytics' ``RTDETRDataset`` with aspect-preserving loading (long side to ``imgsz``) instead
    of the stretch to ``imgsz x imgsz``: its images reach the transforms as YOLO's do."""
    from ultralytics.models.rtdetr.val import RTDETRDataset

    class LetterboxRTDETRDataset(RTDETRDataset):
        def load_image(self, i, rect_mode=True):
            return super().load_image(i=i, rect_mode=True)

    return LetterboxRTDETRDataset


def _letterbox_rtdetr_trainer():
    """An ultralytics RT-DETR trainer whose datasets letterbox (aspect kept, grey padding), as YOLO's do.

    ultralytics' ``RTDETRDataset.load_image`` resizes with ``rect_mode=False``, i.e. stretches every
    image to ``imgsz x imgsz``; ours loads with ``rect_mode=True`` (long side to ``imgsz``) so the
    random affine (training) and LetterBox (validation) centre it on the square canvas with grey
    padding: exactly the path YOLOv10 trains on, and the one :class:`DetectorGeometry` serves.
    Built lazily so this module imports without ultralytics.
    """
    from copy import copy

    from ultralytics.data.utils import get_split_fraction
    from ultralytics.models.rtdetr.train import RTDETRTrainer
    from ultralytics.models.rtdetr.val import RTDETRValidator
    from ultralytics.utils import colorstr

    LetterboxRTDETRDataset = letterbox_rtdetr_dataset_class()

    def build(args, data, img_path, mode, batch, augment, split):
        return LetterboxRTDETRDataset(
            img_path=img_path, imgsz=args.imgsz, batch_size=batch, augment=augment, hyp=args, rect=False,
            cache=args.cache or None, single_cls=args.single_cls or False, prefix=colorstr(f"{mode}: "),
            classes=args.classes, data=data,
            fraction=1.0 if data.get("complete") else get_split_fraction(args.fraction, split))

    class LetterboxRTDETRValidator(RTDETRValidator):
        def build_dataset(self, img_path, mode="val", batch=None):
            return build(self.args, self.data, img_path, mode, batch, False, self.args.split or "val")

    class LetterboxRTDETRTrainer(RTDETRTrainer):
        def build_dataset(self, img_path, mode="train", batch=None):
            return build(self.args, self.data, img_path, mode, batch, mode == "train",
                         "train" if mode == "train" else self.args.split)

        def get_validator(self):
            return LetterboxRTDETRValidator(self.test_loader, save_dir=self.save_dir, args=copy(self.args),
                                            _callbacks=self.callbacks)

    return LetterboxRTDETRTrainer


def _trainer_class(kind: str):
    """The ultralytics trainer for ``kind`` (None: the model's default)."""
    return _letterbox_rtdetr_trainer() if kind == "rtdetr" and RECIPES[kind].preprocess == "letterbox" else None


def _model_class(kind: str):
    if kind == "yolo":
        from ultralytics import YOLO

        return YOLO
    from ultralytics import RTDETR

    return RTDETR


def check_device(device: str) -> str:
    """Refuse a GPU ``device`` (a checked option: "cpu" or a CUDA index such as "0") that torch cannot see;
    returns what the run records (``cpu`` or ``cuda:N <GPU name>``)."""
    if not is_gpu_device(device):
        return "cpu"
    import torch

    if not torch.cuda.is_available():
        raise TrainError(f"GPU {device!r} requested, but torch.cuda.is_available() is False on this machine (torch "
                         f"{torch.__version__}, CUDA build {torch.version.cuda})", field="device",
                         fix="train on the CPU with device='cpu' (--device cpu, the default), or run on a machine "
                             "whose torch sees a CUDA GPU")
    n = torch.cuda.device_count()
    if int(device) >= n:
        raise TrainError(f"GPU {device!r} requested, but torch sees {n} GPU(s) (0..{n - 1})", field="device",
                         fix=f"use device='0'{'' if n < 2 else f' .. {n - 1!r}'}")
    return f"cuda:{device} {torch.cuda.get_device_name(int(device))}"


def checkpoint_rtdetr_arch(path: str | os.PathLike) -> str | None:
    """The RT-DETR architecture (a key of RTDETR_ARCHS) a local ultralytics checkpoint was built from, read from
    the model's yaml file name; None where it names none of ours."""
    import torch

    ck = torch.load(path, map_location="cpu", weights_only=False)
    model = ck.get("ema") or ck.get("model")
    yaml_file = Path(str((getattr(model, "yaml", None) or {}).get("yaml_file", ""))).name
    return next((a for a, cfg in RTDETR_ARCHS.items() if cfg == yaml_file), None)


def _resolve_arch(kind: str, arch: str | None, state: dict, init_weights) -> str | None:
    """The run's RT-DETR architecture (None for YOLO): the option's, checked against a run being resumed and a
    checkpoint it starts from."""
    if kind != "rtdetr":
        if arch is not None:
            raise TrainError(f"arch {arch!r} is an RT-DETR option; YOLOv10 has one architecture", field="arch",
                             fix="leave arch (--arch) out for yolo")
        return None
    if state.get("imgsz") is not None:  # a run in this folder: it keeps its architecture (older runs: tiny)
        done = state.get("arch") or DEFAULT_RTDETR_ARCH
        if arch is not None and arch != done:
            raise TrainError(f"the run in this folder is RT-DETR {done!r}, not {arch!r}", field="arch",
                             fix=f"pass arch={done!r} (--arch {done}) to continue it, or choose another --out")
        return done
    if init_weights is not None and Path(init_weights).is_file():
        start = checkpoint_rtdetr_arch(init_weights)
        if start is not None and arch is not None and arch != start:
            raise TrainError(f"init_weights {init_weights} is an RT-DETR {start!r} checkpoint, not {arch!r}",
                             field="arch", fix=f"pass arch={start!r} (--arch {start}), or a {arch} checkpoint")
        return arch or start or DEFAULT_RTDETR_ARCH
    return arch or DEFAULT_RTDETR_ARCH


def require_dataset(kind: str, data: str | os.PathLike | None) -> None:
    """A detector trains on a dataset: ``data`` may be None only for the ECA (which renders its frames)."""
    if data is None and kind != "eca":
        raise ConfigError("data", f"a dataset is required to train {kind}",
                          "make one with `sourceseek dataset --out DIR` and pass that folder")


def train_detector(kind: str, *, data: str | os.PathLike | None, out: str | os.PathLike,
                   options: DetectorTrainOptions | None = None, **keywords: Any) -> TrainOutcome:
    """Train one detector with ultralytics (on the CPU, or a GPU with ``device``); resumable; export to ONNX;
    optionally ship.

    ``data``: a dataset folder made by ``sourceseek dataset`` (its ``data.yaml``). ``out``: run folder;
    ultralytics writes ``<out>/<kind>/`` (weights/last.pt, best.pt, results.csv). ``options``: a
    :class:`~sourceseek.perception.train_options.DetectorTrainOptions` (the one home of every default,
    unit and check; default: its defaults), with ``keywords`` set on top of it (a keyword of None keeps
    the option's value), so ``train_detector("yolo", data=D, out=O, epochs=1, batch=8)`` is
    ``train_detector("yolo", data=D, out=O, options=DetectorTrainOptions(epochs=1, batch=8))``.

    ``epochs``/``batch``/``imgsz`` left at None take the recipe's (:data:`RECIPES`); ``time_hours`` caps
    the wall time (ultralytics re-plans the epochs and the LR schedule to fit it). With ``resume`` and an
    unfinished ``last.pt`` training continues from it with its original arguments; a finished run is only
    re-exported. ``calibrate``: after export, measure the mean centre offset on the dataset's val split
    and store its correction in the model (:func:`calibrate_center_offset`). ``init_weights``: a local
    ultralytics checkpoint (e.g. the shipped ``perception/models/rtdetr.pt``) whose weights start a fresh
    run instead of the random initialisation of ``configs/*.yaml``; its own training budget is recorded
    in the run state as ``init_from``. ``arch`` (RT-DETR only): tiny (default), r18 or l
    (:data:`~sourceseek.perception.train_options.RTDETR_ARCHS`), all trained letterboxed on the same input;
    a resumed run keeps its own. ``device``: "cpu" (default) or a CUDA GPU ("0"), refused where torch sees
    none (:func:`check_device`); ``workers``: dataloader workers (None: 0 on the CPU, up to 8 on a GPU).
    Architecture, device and workers are recorded in the run state and the exported model's ``train_info``.
    """
    if kind not in DETECTOR_KINDS:
        raise TrainError(f"unknown detector {kind!r}. Fix: use one of {', '.join(DETECTOR_KINDS)}")
    o = build_options(kind, options, **keywords)
    require_dataset(kind, data)
    epochs, time_hours, imgsz, batch, resume, threads = o.epochs, o.time_hours, o.imgsz, o.batch, o.resume, o.threads
    seed, fraction, patience, export, ship, config_dir = o.seed, o.fraction, o.patience, o.export, o.ship, o.config_dir
    val, hyper, calibrate, init_weights = o.val, o.hyper, o.calibrate, o.init_weights
    phase_frames = o.phase_frames
    recipe = RECIPES[kind]
    geo = dataset_geometry(data)
    device = o.device
    device_name = check_device(device)
    workers = default_workers(device) if o.workers is None else int(o.workers)
    configure_ultralytics(config_dir)
    import torch

    if threads is not None:
        torch.set_num_threads(int(threads))
    out = Path(out).resolve()
    run_dir = out / kind
    last = run_dir / "weights" / "last.pt"
    best = run_dir / "weights" / "best.pt"
    state = _load_state(run_dir)
    arch = _resolve_arch(kind, o.arch, state, init_weights)
    config = recipe.config if arch is None else rtdetr_config(arch)
    cls = _model_class(kind)
    imgsz = int(imgsz or state.get("imgsz") or recipe.imgsz)
    epochs = int(epochs or recipe.epochs)
    batch = int(batch or recipe.batch)

    finished = False
    if last.is_file() and resume:
        finished, done = _checkpoint_finished(last)
    elif last.is_file() and not resume:
        raise TrainError(f"{run_dir} already holds a training run. Fix: pass resume=True (on the command line: "
                         f"leave --no-resume out) to continue it, or choose another --out")
    trainer = _trainer_class(kind)
    t0 = time.time()
    pin_threads = None
    if threads is not None:  # ultralytics' select_device resets torch to min(8, cores - 1) threads: restore ours
        def pin_threads(_trainer, n=int(threads)):
            torch.set_num_threads(n)
    if not finished:
        if last.is_file():
            model = cls(str(last))
            if pin_threads is not None:
                model.add_callback("on_pretrain_routine_end", pin_threads)
            model.train(resume=str(last), workers=workers, device=device, plots=False, trainer=trainer)
        else:
            if init_weights is not None:
                init = Path(init_weights).resolve()
                if not init.is_file():
                    raise TrainError(f"init_weights {init_weights}: no such file. Fix: pass a local ultralytics "
                                     f"checkpoint (.pt), e.g. {MODELS_DIR / (kind + '.pt')}")
                model = cls(str(init))
                state["init_from"] = {"weights": str(init), "train_info": _checkpoint_train_info(init)}
            else:
                model = cls(str(CONFIGS_DIR / config))
            if kind == "yolo" and init_weights is None:
                model.add_callback("on_pretrain_routine_end", _apply_small_box_prior)
            if pin_threads is not None:
                model.add_callback("on_pretrain_routine_end", pin_threads)
            args = dict(data=geo["data_yaml"], epochs=epochs, imgsz=imgsz, batch=batch, device=device, workers=workers,
                        cache="ram", plots=False, amp=False, pretrained=False, project=str(out), name=kind,
                        exist_ok=True, seed=int(seed), deterministic=True, val=val, patience=int(patience),
                        fraction=float(fraction), optimizer="auto", verbose=True, save_period=-1)
            if time_hours:
                args["time"] = float(time_hours)
            if init_weights is not None:
                args["pretrained"] = str(init)  # ultralytics drops the loaded weights when pretrained=False
            args.update(recipe.hyper)
            if hyper:
                args.update(hyper)
            state.update(imgsz=imgsz, batch=batch, epochs_requested=epochs, time_hours=time_hours, arch=arch,
                         config=config,
                         dataset=geo, started_utc=time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
                         hyper={k: v for k, v in args.items() if k not in ("project", "data")})
            _write_json_atomic(_state_path(run_dir), state)
            model.train(**args, trainer=trainer)
    wall = time.time() - t0
    state["wall_s"] = float(state.get("wall_s", 0.0)) + wall
    if not finished:  # the machine of each session (a run may resume elsewhere)
        state["devices"] = list(state.get("devices", [])) + [{"device": device_name, "workers": workers,
                                                               "torch": torch.__version__, "wall_s": round(wall, 1)}]
    state["sessions"] = int(state.get("sessions", 0)) + (0 if finished else 1)
    _, epochs_done = _checkpoint_finished(last) if last.is_file() else (True, 0)
    state["epochs_done"] = epochs_done
    results_csv = run_dir / "results.csv"
    if results_csv.is_file():
        state["last_metrics"] = _last_csv_row(results_csv)
    _write_json_atomic(_state_path(run_dir), state)
    weights = best if best.is_file() else last
    if not weights.is_file():
        raise TrainError(f"training in {run_dir} produced no weights. Look at the log above")
    onnx_path = shipped = None
    info = _train_info(kind, geo, state, imgsz)
    if export:
        onnx_path = export_onnx(kind, weights, run_dir / f"{kind}.onnx", image_hw=geo["image_hw"],
                                render_scale=geo["render_scale"], imgsz=imgsz, train_info=info)
        if calibrate:
            calibrate_center_offset(onnx_path, data)
            if phase_frames:
                calibrate_phase_correction(onnx_path, n_frames=phase_frames, require=False)
        if ship:
            shipped = ship_model(onnx_path, kind, weights)
    return TrainOutcome(kind, run_dir, weights, onnx_path, shipped, epochs_done, float(state["wall_s"]), info)


def _checkpoint_train_info(path: Path) -> dict:
    """The budget a local checkpoint was trained with (epochs, imgsz, and what else it recorded)."""
    import torch

    ck = torch.load(path, map_location="cpu", weights_only=False)
    args = ck.get("train_args") or {}
    return {k: args.get(k) for k in ("epochs", "imgsz", "batch", "time", "data") if k in args} | {
        "epoch": ck.get("epoch"), "date": ck.get("date")}


def _last_csv_row(path: Path) -> dict:
    import csv

    with open(path) as fh:
        rows = list(csv.DictReader(fh))
    if not rows:
        return {}
    return {k.strip(): v.strip() for k, v in rows[-1].items() if k}


def _train_info(kind: str, geo: dict, state: dict, imgsz: int) -> dict:
    import torch
    import ultralytics

    sessions = state.get("devices") or [{"device": "cpu"}]
    arch = state.get("arch") or (DEFAULT_RTDETR_ARCH if kind == "rtdetr" else None)
    return {
        "kind": kind,
        "arch": arch,
        "config": state.get("config") or (RECIPES[kind].config if arch is None else rtdetr_config(arch)),
        "device": ", ".join(dict.fromkeys(str(d.get("device")) for d in sessions)),
        "imgsz": imgsz,
        "batch": state.get("batch"),
        "epochs_done": state.get("epochs_done"),
        "time_hours": state.get("time_hours"),
        "wall_s": round(float(state.get("wall_s", 0.0)), 1),
        "dataset": geo.get("data_yaml"),
        "n_train_images": geo.get("n_train_images"),
        "machine": f"{platform.machine()} {os.cpu_count()} cores, {platform.system()}",
        "torch": torch.__version__,
        "ultralytics": ultralytics.__version__,
        "last_metrics": state.get("last_metrics", {}),
        "init_from": state.get("init_from"),
    }


# --------------------------------------------------------------------------- export


def export_onnx(kind: str, weights: str | os.PathLike, out_path: str | os.PathLike, *,
                image_hw: tuple[int, int], render_scale: int, imgsz: int | None = None,
                max_det: int | None = None, train_info: dict | None = None, head: str | None = None,
                config_dir: str | os.PathLike | None = None) -> Path:
    """Export an ultralytics checkpoint to ONNX with sourceseek metadata; written atomically.

    The graph has a dynamic batch (and spatial) axis and is simplified with onnxslim. RT-DETR
    ends in its decoder: (B, K, 6) normalised cx, cy, w, h, score, class, K = ``max_det``.
    YOLOv10 ``head="one2one"`` (NMS-free): (B, K, 6) xyxy in input px, score, class;
    ``head="one2many"``: the dense head (B, 4 + nc, anchors), cx, cy, w, h in input px and class
    scores, decoded with our NMS at serving time. Default: the recipe's head.
    """
    if kind not in DETECTOR_KINDS:
        raise TrainError(f"unknown detector {kind!r}. Fix: use one of {', '.join(DETECTOR_KINDS)}")
    weights = Path(weights)
    if not weights.is_file():
        raise TrainError(f"checkpoint {weights} not found. Fix: train first (`sourceseek train {kind} ...`)")
    recipe = RECIPES[kind]
    imgsz = int(imgsz or recipe.imgsz)
    max_det = int(max_det or recipe.max_det)
    head = head or recipe.head
    if head not in ("one2one", "one2many") or (kind == "rtdetr" and head != "one2one"):
        raise TrainError(f"head {head!r} is not available for {kind}. Fix: use 'one2one' (rtdetr, yolo) or "
                         f"'one2many' (yolo)")
    boxes = recipe.boxes if head == "one2one" else "cxcywh_input_px_dense"
    input_hw = network_input_hw(kind, tuple(image_hw), imgsz)
    configure_ultralytics(config_dir)
    import onnx

    cls = _model_class(kind)
    with tempfile.TemporaryDirectory(prefix="sourceseek-export-") as tmp:
        local = Path(tmp) / weights.name
        shutil.copyfile(weights, local)  # ultralytics writes the .onnx next to the weights
        model = cls(str(local))
        exported = model.export(format="onnx", imgsz=list(input_hw), dynamic=True, simplify=True,
                                nms=False if head == "one2one" else None,
                                max_det=max_det, device="cpu", half=False, batch=1, verbose=False)
        proto = onnx.load(str(exported))
    n_params = int(sum(math.prod(t.dims) for t in proto.graph.initializer))
    gflops = _gflops(model, input_hw)
    geometry = DetectorGeometry.build(image_hw=image_hw, input_hw=input_hw, render_scale=render_scale,
                                      preprocess=recipe.preprocess)
    meta = {
        "format_version": FORMAT_VERSION,
        "kind": kind,
        "render_scale": str(int(render_scale)),
        "image_hw": f"{int(image_hw[0])},{int(image_hw[1])}",
        "input_hw": f"{input_hw[0]},{input_hw[1]}",
        "preprocess": recipe.preprocess,
        "boxes": boxes,
        "head": head,
        "nms_iou": "0.7",
        "box_fusion": "1" if head == "one2many" else "0",
        "fuse_iou": "0.5",
        "fuse_min_score": "0.02",
        "max_det": str(max_det),
        "imgsz": str(imgsz),
        "params": str(n_params),
        "gflops": f"{gflops:.4f}" if gflops is not None else "",
        "resized_hw": f"{geometry.resized_hw[0]},{geometry.resized_hw[1]}",
        "train_info": json.dumps(train_info or {}, default=str),
    }
    existing = {p.key: p for p in proto.metadata_props}
    for k, v in meta.items():
        key = METADATA_PREFIX + k
        if key in existing:
            existing[key].value = v
        else:
            entry = proto.metadata_props.add()
            entry.key, entry.value = key, v
    out_path = Path(out_path)
    return atomic_write_with(out_path, lambda tmp: onnx.save(proto, str(tmp)))


def set_onnx_metadata(path: str | os.PathLike, values: dict[str, str]) -> None:
    """Set sourceseek metadata entries (keys without the prefix) of an ONNX file, atomically."""
    import onnx

    path = Path(path)
    proto = onnx.load(str(path))
    existing = {p.key: p for p in proto.metadata_props}
    for k, v in values.items():
        key = METADATA_PREFIX + k
        if key in existing:
            existing[key].value = str(v)
        else:
            entry = proto.metadata_props.add()
            entry.key, entry.value = key, str(v)
    atomic_write_with(path, lambda tmp: onnx.save(proto, str(tmp)))


def calibrate_center_offset(onnx_path: str | os.PathLike, data: str | os.PathLike, *, split: str = "val",
                            max_err_px: float = 2.0) -> dict:
    """Measure the detector's mean centre error on a dataset split and store its negative as the
    model's ``center_correction_px`` (a constant shift in map px applied to every box).

    Uses the ``manifest.csv`` truth (x_px, y_px) of ``split`` (default: the validation split of
    the training dataset; never the test sets of the benchmarks). Frames without a detection or
    with an error above ``max_err_px`` are left out; with fewer than 20 usable frames the model is
    left uncorrected (recorded as skipped). Returns the statistics it wrote.
    """
    from PIL import Image

    from sourceseek.perception.detectors import OnnxDetector
    from sourceseek.world.dataset import read_manifest

    root = _data_yaml(data).parent
    if not (root / "manifest.csv").is_file():  # not made by `sourceseek dataset`: no sub-pixel truth to calibrate on
        stats = {"center_correction_px": "0,0",
                 "calibration": json.dumps({"skipped": f"no manifest.csv in {root}"})}
        set_onnx_metadata(onnx_path, stats)
        return stats
    rows = [r for r in read_manifest(root) if r["split"] == split]
    if not rows:
        raise TrainError(f"{root}: no '{split}' images in manifest.csv. Fix: export the dataset with a {split} split")
    set_onnx_metadata(onnx_path, {"center_correction_px": "0,0"})
    det = OnnxDetector(onnx_path)
    err = []
    for r in rows:
        with Image.open(root / r["file"]) as im:
            img = np.asarray(im.convert("RGB"))
        c = det.detect(img).detections.best_center_px()
        if c is not None:
            e = c - np.array([r["x_px"], r["y_px"]])
            if np.hypot(*e) <= max_err_px:
                err.append(e)
    if len(err) < 20:  # an undertrained model (smoke runs): leave it uncorrected, say so in the metadata
        stats = {"center_correction_px": "0,0",
                 "calibration": json.dumps({"split": split, "n": len(err), "frames": len(rows),
                                            "skipped": "fewer than 20 usable detections"})}
        set_onnx_metadata(onnx_path, stats)
        return stats
    err = np.asarray(err)
    mean = err.mean(axis=0)
    stats = {"center_correction_px": f"{-mean[0]:.4f},{-mean[1]:.4f}",
             "calibration": json.dumps({"split": split, "n": int(len(err)), "frames": len(rows),
                                        "mean_err_px": mean.round(4).tolist(),
                                        "rmse_before_px": float(np.sqrt(np.mean(np.sum(err ** 2, axis=1)))),
                                        "rmse_after_px": float(np.sqrt(np.mean(np.sum((err - mean) ** 2, axis=1))))})}
    set_onnx_metadata(onnx_path, stats)
    return stats


PHASE_CALIBRATION_SEED = 515  # frames no benchmark or test set uses (evaluate: 20261213; ECA training: 0)


def calibrate_phase_correction(onnx_path: str | os.PathLike, *, n_frames: int = 3000,
                               seed: int = PHASE_CALIBRATION_SEED, backgrounds=None, degraded_fraction: float = 0.5,
                               max_err_px: float = 2.0, require: bool = True, progress=None) -> dict:
    """Fit the detector's sub-pixel phase correction (:mod:`sourceseek.perception.subpixel`) and store it in
    the model's metadata as ``phase_correction``.

    Frames: ``n_frames`` rendered on the fly (``render_eca_frames``: positions uniform over the free map,
    cycling through ``backgrounds``, default every shipped background; ``degraded_fraction`` of them with one
    camera degradation of the training grid; no occlusions), seed ``seed``. The errors are those of the
    highest-confidence box after the constant centre correction, where it is within ``max_err_px``; half the
    frames are held out to measure the correction (recorded in the metadata's ``fit``), then it is refitted on
    all of them. Returns the fit statistics. With fewer than 400 usable detections (an undertrained model) it
    raises, or with ``require=False`` records why (metadata ``phase_calibration``); either way the model file keeps
    what it had.
    """
    from sourceseek.perception.detectors import OnnxDetector
    from sourceseek.perception.eca_training import default_training_backgrounds, render_eca_frames
    from sourceseek.perception.subpixel import fit_phase_correction

    det = OnnxDetector(onnx_path)
    det.phase_correction = None  # measure the uncorrected model (the file is written only on success)
    bgs = list(backgrounds) if backgrounds is not None else default_training_backgrounds()
    data = render_eca_frames(int(n_frames), backgrounds=bgs, scale=det.render_scale, seed=int(seed),
                             degraded_fraction=degraded_fraction, progress=progress)
    est = np.full((len(data.frames), 2), np.nan)
    for i0 in range(0, len(data.frames), 64):
        for k, r in enumerate(det.detect_batch(data.frames[i0:i0 + 64])):
            c = r.detections.best_center_px()
            if c is not None:
                est[i0 + k] = c
    err = est - data.positions_px
    ok = np.all(np.isfinite(err), axis=1) & (np.hypot(err[:, 0], err[:, 1]) <= max_err_px)
    if ok.sum() < 400 and not require:
        stats = {"skipped": f"{int(ok.sum())} of {len(err)} frames with a detection within {max_err_px} px; "
                            f"the fit needs 400", "seed": int(seed)}
        set_onnx_metadata(onnx_path, {"phase_calibration": json.dumps(stats)})
        return stats
    if ok.sum() < 400:
        raise TrainError(f"{onnx_path}: only {int(ok.sum())} of {len(err)} calibration frames have a detection within "
                         f"{max_err_px} px; the phase correction needs 400. Fix: train the detector further, or pass "
                         f"more frames")
    centres_in = det.geometry.map_xy_to_input(est[ok] - det.center_correction_px[:2])
    pc = fit_phase_correction(centres_in, err[ok], period_input_px=8.0, seed=int(seed))
    fit = dict(pc.fit, seed=int(seed), rendered_frames=int(len(err)), backgrounds=len(bgs),
               degraded_fraction=degraded_fraction, max_err_px=max_err_px)
    pc = dataclasses.replace(pc, fit=fit)
    set_onnx_metadata(onnx_path, {"phase_correction": pc.to_json(), "phase_calibration": ""})
    return fit


def phase_correction_row(meta: dict) -> str:
    """The model card's table row for the sub-pixel phase correction (metadata ``phase_correction``)."""
    if not meta.get("phase_correction"):
        return "| phase correction | none |"
    from sourceseek.perception.subpixel import PhaseCorrection

    pc = PhaseCorrection.from_json(meta["phase_correction"])
    f = pc.fit or {}
    return (f"| phase correction | 2-D Fourier series of the box centre's phase on the {pc.period_input_px:g}-input-px "
            f"stride grid, {len(pc.coef_x)} terms per axis (`sourceseek.perception.subpixel`), fitted on "
            f"{f.get('frames')} detections of {f.get('rendered_frames')} frames rendered for it (seed {f.get('seed')}, "
            f"{f.get('backgrounds')} background entries, {100 * float(f.get('degraded_fraction', 0)):.0f} % degraded, "
            f"none used by a benchmark); held-out half: RMSE {f.get('holdout_rmse_before_px')} -> "
            f"{f.get('holdout_rmse_after_px')} px (x {f.get('holdout_rmse_x_before_px')} -> "
            f"{f.get('holdout_rmse_x_after_px')}, y {f.get('holdout_rmse_y_before_px')} -> "
            f"{f.get('holdout_rmse_y_after_px')}) |")


def _gflops(model, input_hw) -> float | None:
    try:
        from ultralytics.utils.torch_utils import get_flops

        return float(get_flops(model.model, imgsz=list(input_hw)))
    except Exception:
        return None


def _atomic_copy(src: Path, dst: Path) -> None:
    atomic_write_with(dst, lambda tmp: shutil.copyfile(src, tmp))


def ship_model(onnx_path: str | os.PathLike, kind: str, weights: str | os.PathLike | None = None) -> Path:
    """Copy an exported model into the package (``perception/models/<kind>.onnx``), atomically;
    with ``weights``, also its ultralytics checkpoint as ``<kind>.pt`` (eager comparisons, fine-tuning)."""
    src = Path(onnx_path)
    size_mb = src.stat().st_size / 2**20
    if size_mb > 20:
        raise TrainError(f"{src} is {size_mb:.1f} MB; shipped models must be <= 20 MB. Fix: use a smaller config")
    from sourceseek.perception.detectors import OnnxDetector

    OnnxDetector(src, kind=kind)  # refuse to ship something the runtime cannot load
    MODELS_DIR.mkdir(parents=True, exist_ok=True)
    dst = MODELS_DIR / f"{kind}.onnx"
    _atomic_copy(src, dst)
    if weights is not None:
        w = Path(weights)
        if w.stat().st_size > 20 * 2**20:
            raise TrainError(f"{w} is over 20 MB; not shipped")
        _atomic_copy(w, MODELS_DIR / f"{kind}.pt")
    return dst


# --------------------------------------------------------------------------- model cards

_ARCH = {
    "yolo": ("YOLOv10n (ultralytics `yolov10n.yaml` scale n: depth 0.33, width 0.25; nc = 1): C2f/SCDown "
             "backbone, SPPF + PSA, PAN neck, v10Detect head (P3-P5, strides 8/16/32, DFL reg_max 16). "
             "Trained from scratch; the DFL box biases start from a small-box prior "
             "(`training.small_box_prior`) because the robot's box is only 8 x 5 input px."),
    "rtdetr": ("RT-DETR-tiny (`configs/rtdetr-tiny.yaml`): YOLOv8n-like Conv/C2f backbone (16-256 channels, "
               "P3-P5), AIFI transformer layer on P5, RepC3 CCFM neck at 128 channels, RTDETRDecoder with "
               "hidden dim 128, 100 queries, 4 heads, 4 sampling points, 3 decoder layers, FFN 512. "
               "Trained here (no hub weights); see Training for the phases."),
    "rtdetr-r18": ("RT-DETR-R18 class (`configs/rtdetr-r18.yaml`): ResNet-18-class backbone (7x7 stem + max-pool, "
                   "[2, 2, 2, 2] basic residual blocks at 64-512 channels, a 3x3 stride-2 conv into each stage "
                   "after the first), AIFI on P5, RepC3 CCFM neck at 256 channels, RTDETRDecoder with hidden dim "
                   "256, 300 queries, 8 heads, 4 sampling points, 3 decoder layers, FFN 1024. Trained here from "
                   "scratch (no hub weights)."),
    "rtdetr-l": ("RT-DETR-l (`configs/rtdetr-l.yaml`, ultralytics' bundled `rtdetr-l.yaml` with nc = 1): HGNetv2 "
                 "backbone, AIFI, RepC3 CCFM neck at 256 channels, RTDETRDecoder with hidden dim 256, 300 queries, "
                 "6 decoder layers. Trained here from scratch (no hub weights)."),
}
_TITLES = {"yolo": "YOLOv10n", "rtdetr": "RT-DETR-tiny", "rtdetr-r18": "RT-DETR-R18", "rtdetr-l": "RT-DETR-l"}


def _card_key(kind: str, info: dict) -> str:
    """The architecture text and title of a model card: ``kind``, or ``rtdetr-<arch>`` beyond the tiny one."""
    arch = info.get("arch")
    return f"rtdetr-{arch}" if kind == "rtdetr" and arch not in (None, DEFAULT_RTDETR_ARCH) else kind


def _dataset_recipe_text(data_yaml) -> str:
    """The ``sourceseek dataset`` command that made a dataset, from its ``config.json`` (a model card's
    data line); the folder's own words when the file is not there any more."""
    cfg_path = Path(str(data_yaml or "")).parent / "config.json"
    try:
        cfg = json.loads(cfg_path.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return "`sourceseek dataset` (its config.json is not on this machine)"
    bgs = cfg.get("backgrounds") or []
    cmd = f"sourceseek dataset --n {cfg.get('n')} --seed {cfg.get('seed')}"
    if cfg.get("degrade_mix"):
        cmd += f" --degrade-mix {cfg['degrade_mix']}"
        from sourceseek.world.camera_levels import TRAIN_LEVEL_GRID, parse_degrade_mix

        mix = parse_degrade_mix(cfg["degrade_mix"])
        levels = ", ".join(f"{lv:g}" for lv in TRAIN_LEVEL_GRID if lv <= mix.max_level)
        what = (f"a seeded camera model per image, in the manifest's camera_model column: {100 * mix.p_clean:.0f} % "
                f"clean, the rest one effect or all of them at a level in {{{levels}}}, sourceseek.world.camera_levels"
                if mix.is_random else f"camera models {mix.text}, one per image")
    elif cfg.get("degrade"):
        cmd += f" --degrade {cfg['degrade']}"
        what = f"camera model {cfg['degrade']}"
    else:
        cmd += " --noise mild" if str(cfg.get("noise", "")).startswith("NoiseRange") else " --noise none"
        what = "mild random camera noise per image" if "NoiseRange" in str(cfg.get("noise")) else "no camera noise"
    cmd += f" -b {','.join(bgs)}" if len(bgs) <= 4 else f" -b <all {len(bgs)} shipped backgrounds>"
    occ = "occlusion bubbles" if cfg.get("occlusion") else "no occlusions"
    return (f"`{cmd}` ({what}; {occ}; {100 * float(cfg.get('trajectory_fraction', 0)):.0f} % of the positions "
            "along trajectories)")


def model_card_markdown(kind: str, onnx_path: str | os.PathLike, bench: dict | None = None) -> str:
    """A model card (Markdown) from the model's metadata and, if given, a benchmark result of
    ``benchmarks/bench_detectors.py`` for this kind."""
    from sourceseek.perception.detectors import OnnxDetector

    det = OnnxDetector(onnx_path, kind=kind)
    meta = det.metadata
    info = json.loads(meta.get("train_info") or "{}")
    lm = info.get("last_metrics", {})
    size_mb = Path(onnx_path).stat().st_size / 2**20
    card = _card_key(kind, info)
    cmd = f"sourceseek train {kind}" + (f" --arch {info['arch']}" if card != kind else "")
    lines = [
        f"# {_TITLES[card]} robot detector (`{kind}.onnx`)",
        "",
        f"**Architecture.** {_ARCH[card]}",
        "",
        "| | |",
        "|---|---|",
        f"| parameters (ONNX graph) | {int(meta.get('params', 0)):,} |",
        f"| FLOPs per frame | {float(meta.get('gflops') or 'nan'):.2f} GFLOPs at input {det.network_input_hw[0]} x "
        f"{det.network_input_hw[1]} (ultralytics `get_flops`) |",
        f"| camera image | {det.input_shape[0]} x {det.input_shape[1]} RGB uint8 = the 60 x 100 px map at "
        f"`Camera(scale={det.render_scale})` |",
        f"| network input | {det.network_input_hw[0]} x {det.network_input_hw[1]}, `{meta.get('preprocess')}` "
        f"(bilinear, half-pixel centres, as OpenCV INTER_LINEAR) |",
        f"| output | `{meta.get('boxes')}` ({meta.get('head', 'one2one')} head), decoded in numpy to boxes in "
        f"map px; estimate = centre of the highest-confidence box"
        + (" after score-weighted fusion of the overlapping candidates (IoU > "
           f"{meta.get('fuse_iou')}, score >= {meta.get('fuse_min_score')})" if meta.get("box_fusion") == "1" else "")
        + " |",
        f"| centre correction | {meta.get('center_correction_px', '0,0')} map px (constant shift; mean error on the "
        f"training dataset's val split: {meta.get('calibration', 'n/a')}) |",
        phase_correction_row(meta),
        f"| file | {size_mb:.1f} MB ONNX (opset from ultralytics' exporter, onnxslim), dynamic batch; "
        f"`{kind}.pt` = the ultralytics checkpoint it was exported from |",
        "",
        "**Training.**",
        f"`{cmd} --data DATA --out RUN` (ultralytics {info.get('ultralytics')}, torch "
        f"{info.get('torch')}, {'CPU' if (info.get('device') or 'cpu') == 'cpu' else info['device']}, offline, "
        "`plots=False`, `amp=False`, "
        "`pretrained=False`).",
        f"Data: `{info.get('dataset')}` — {info.get('n_train_images')} training images made with "
        f"{_dataset_recipe_text(info.get('dataset'))}.",
        f"imgsz {info.get('imgsz')}, batch {info.get('batch')}, epochs {info.get('epochs_done')} "
        f"(wall-time cap {info.get('time_hours')} h), wall time {float(info.get('wall_s', 0)) / 60:.1f} min on "
        f"{info.get('machine')} (shared with other jobs).",
    ]
    init = info.get("init_from")
    if init:
        ti = init.get("train_info") or {}
        lines += [
            f"Initialised from `{Path(init['weights']).name}` (a local checkpoint, not a hub download), itself "
            f"trained for {ti.get('epochs')} epochs at imgsz {ti.get('imgsz')} (batch {ti.get('batch')}, wall-time "
            f"cap {ti.get('time')} h) on `{ti.get('data')}`; **total budget: {(ti.get('epochs') or 0)} + "
            f"{info.get('epochs_done')} epochs**"
            + (", both phases on the same dataset." if str(ti.get("data")) == str(info.get("dataset")) else "."),
        ]
    lines += [
        "Augmentation (shared by both detectors, `train_options._AUG`): flips (both axes), HSV jitter, translate 0.1; "
        "no scale/mosaic/mixup (the sprite has a fixed size).",
        "",
        "Last epoch validation (ultralytics, val split of the training dataset): "
        + ", ".join(f"{k.split('/')[-1]} {float(v):.3f}" for k, v in lm.items()
                    if k.startswith("metrics/")) + ".",
    ]
    if bench:
        o = bench["onnx"]
        lines += [
            "",
            f"**Measured** (`python benchmarks/bench_detectors.py`, {bench.get('frames', o['frames'])} fresh frames on "
            f"clean `{bench.get('background', 'grassland')}`, seed not used in training, "
            f"{bench.get('threads', 1)} onnxruntime thread, {bench.get('machine', '')}):",
            "",
            "| metric | value |",
            "|---|---|",
            f"| position RMSE (Euclidean, map px) | {o['rmse_px']:.3f} (median {o['median_err_px']:.3f}, max "
            f"{o['max_err_px']:.3f}; no detection in {o['no_detection']}/{o['frames']}) |",
            f"| ms/frame, batch 1, end to end | mean {o['mean_ms']:.2f}, p95 {o['p95_ms']:.2f} (pre "
            f"{o['stages_mean_ms']['pre']:.2f}, infer {o['stages_mean_ms']['infer']:.2f}, post "
            f"{o['stages_mean_ms']['post']:.2f}) |",
        ]
        if "onnx_no_fusion" in bench and meta.get("box_fusion") == "1":
            nf = bench["onnx_no_fusion"]
            lines.append(f"| RMSE without box fusion (the network's best box) | {nf['rmse_px']:.3f} px |")
        if "batch" in bench:
            lines.append(f"| throughput, batch {bench['batch']['batch']} | {bench['batch']['frames_per_s']:.0f} "
                         f"frames/s |")
        if isinstance(bench.get("eager"), dict):
            e = bench["eager"]
            lines.append(f"| eager ultralytics (torch) | {e['mean_ms']:.2f} ms/frame, RMSE {e['rmse_px']:.3f} px; "
                         f"ONNX path {bench['speedup_vs_eager']:.1f}x faster, max centre difference "
                         f"{bench['onnx_vs_eager_max_diff_px']:.4f} px |")
    if bench and bench.get("regimes"):
        lines += ["", f"**Degraded frames** (`bench_detectors.py --regimes ...`, {bench.get('regime_frames', '')} "
                  f"frames per regime over {bench.get('regime_backgrounds', 'the paper backgrounds')}; camera model "
                  "of sourceseek.perception.regimes):", "",
                  "| regime | RMSE px | miss | > 2 px | miss or > 2 px |", "|---|---|---|---|---|"]
        for reg, a in bench["regimes"].items():
            lines.append(f"| {md_cell(reg)} | {a['rmse_px']:.3f} | {a['miss_rate']:.3f} | {a['gross_rate']:.3f} | "
                         f"{a['fail_rate']:.3f} |")
    lines += ["", f"Rebuild: `sourceseek dataset --out DATA ...` then `{cmd} --data DATA --out RUN "
              "--ship` (copies `RUN/<kind>/<kind>.onnx` into `perception/models/`).", ""]
    return "\n".join(lines)
