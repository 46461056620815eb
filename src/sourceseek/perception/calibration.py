"""Score thresholds calibrated on robot-free frames: a frame without a robot gives no estimate.

A detector always scores something: on an all-white frame the shipped YOLO's best box scored
0.32, on uniform noise RT-DETR's 0.82 (issue 13). Below the detector's ``conf_threshold`` a box
is dropped, and a frame with no box left gives no estimate (the loop dead-reckons on). The
threshold is therefore a **stored, calibrated parameter** of each model file, not a constant:

* :func:`calibrate_score_threshold` (``max_miss_rate`` bounds what it may cost) renders robot-free frames (blank: white, black, greys,
  solid colours; noise: uniform, Gaussian, salt-and-pepper; textures: every shipped background
  full-frame, the scene without the robot, the scene with occlusion bubbles) and frames with the
  robot (the paper's four backgrounds, clean and occluded). Half of the robot-free frames
  (by seed) calibrate: the threshold is the smallest score above a ``1 - target_fpr`` share of
  their best boxes (and above the uncalibrated 0.25); the other half measures the
  false-positive rate honestly, and the robot frames measure what it costs (missed robots).
* :func:`calibrate_scene_threshold` calibrates for **a user's own scene** instead (``sourceseek calibrate
  --backgrounds FILE --out DIR``): a background the detectors never saw can score the robot lower than any
  training background did (on the shaded relief of ``benchmarks/make_unseen_background.py`` the shipped
  RT-DETR threshold, 0.879, drops 18 % of clean frames and 68 % under ``mild``). Since the world renders the
  robot at known positions, the threshold is chosen on labelled frames of that scene: the smallest score
  at which at most ``max_gross_rate`` of the robot frames give a wrong estimate (the best box more than 2 px
  off); a frame's outcome is its best box, so misses grow and gross errors shrink as the threshold rises, and
  the smallest admissible one keeps the most estimates. Half of the frames (by seed) calibrate, the other
  half measures. :func:`write_scene_models` puts the models and those thresholds into a folder for
  ``--models-dir``.
* :func:`write_thresholds` stores the result in ``score_thresholds.json`` next to the models,
  keyed by the model file's SHA-256; :func:`stored_threshold` reads it back. ``load_detector``
  uses the stored value for a model whose hash matches and the uncalibrated 0.25 otherwise (a
  retrained model is recalibrated with ``sourceseek calibrate [--models-dir DIR]``).
"""

from __future__ import annotations

import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from sourceseek.io import atomic_write_json

__all__ = ["UNCALIBRATED_THRESHOLD", "THRESHOLDS_FILE", "ThresholdCalibration", "robot_free_frames", "robot_frames",
           "calibrate_score_threshold", "write_thresholds", "stored_threshold", "model_sha256",
           "SceneCalibration", "calibrate_scene_threshold", "scene_threshold", "write_scene_models",
           "SCENE_GROSS_PX", "train_scene_eca", "SCENE_ECA_FOLDER"]

from sourceseek.perception.thresholds import (THRESHOLDS_FILE, UNCALIBRATED_THRESHOLD, model_sha256,
                                              read_thresholds, stored_threshold)


# ------------------------------------------------------------------ the frames


def robot_free_frames(shape: tuple[int, int, int], *, seed: int = 0, scale: int = 2) -> dict[str, list[np.ndarray]]:
    """Frames of ``shape`` (H, W, 3) without a robot, by family: "blank", "noise", "texture"."""
    from sourceseek.world import Camera, paper_scenario
    from sourceseek.world.background import list_backgrounds, load_background
    from sourceseek.world.disturbances import OcclusionSpec

    H, W = int(shape[0]), int(shape[1])
    rng = np.random.default_rng([int(seed), 0xF9EE])
    blank = [np.full((H, W, 3), v, np.uint8) for v in (0, 32, 64, 96, 128, 160, 192, 224, 255)]
    blank += [np.broadcast_to(rng.integers(0, 256, 3, dtype=np.uint8), (H, W, 3)).copy() for _ in range(9)]
    noise = [rng.integers(0, 256, (H, W, 3), dtype=np.uint8) for _ in range(6)]
    noise += [np.clip(rng.normal(rng.uniform(60, 200), s, (H, W, 3)), 0, 255).astype(np.uint8)
              for s in (5, 10, 20, 40, 60, 80)]
    for frac in (0.02, 0.05, 0.1, 0.2, 0.3, 0.5):
        img = np.full((H, W, 3), int(rng.integers(40, 220)), np.uint8)
        m = rng.random((H, W)) < frac
        img[m] = rng.choice(np.array([0, 255], np.uint8), size=(int(m.sum()), 1))
        noise.append(img)
    texture = []
    sc = paper_scenario()
    for name in list_backgrounds():
        full = load_background(name, W * 2, H * 2)
        texture.append(np.ascontiguousarray(full[:H, :W]))  # a full-frame crop at twice the scene's zoom
        texture.append(np.ascontiguousarray(np.flip(load_background(name, W, H), axis=int(rng.integers(0, 2)))))
        cam = Camera(sc, background=name, scale=scale)
        if cam.image_shape == (H, W, 3):
            texture.append(cam.static_layer.copy())
            occ = Camera(sc, background=name, scale=scale, occlusion=OcclusionSpec(), seed=int(seed))
            for fi in range(2):
                texture.append(occ._disturb(occ.static_layer.copy(), int(rng.integers(0, 10_000)) + fi))
    return {"blank": blank, "noise": noise, "texture": texture}


def robot_frames(*, n_per_condition: int = 12, seed: int = 0, scale: int = 2, backgrounds=None,
                 degrade: str = "clean") -> tuple[list[np.ndarray], np.ndarray]:
    """Frames with the robot and the true positions (px): each background (default: the paper's four;
    shipped names or image files) clean and with occlusion bubbles, and, where ``degrade`` (camera-model
    text, e.g. "mild") is not "clean", under that camera model with and without the bubbles as well."""
    from sourceseek.config import PAPER_BACKGROUNDS
    from sourceseek.world import Camera, paper_scenario
    from sourceseek.world.camera_model import parse_degrade
    from sourceseek.world.disturbances import OcclusionSpec
    from sourceseek.world.sampling import sample_positions

    sc = paper_scenario()
    pos, _ = sample_positions(sc, n_per_condition, seed=int(seed) + 17, trajectory_fraction=0.0)
    deg = parse_degrade(degrade)
    cams = [None] if deg.to_text() == "clean" else [None, deg]
    vel_rng = np.random.default_rng([int(seed), 0xB10])
    frames, truth = [], []
    for bg in (PAPER_BACKGROUNDS if backgrounds is None else tuple(backgrounds)):
        for model in cams:
            for occ in (None, OcclusionSpec()):
                cam = Camera(sc, background=bg, scale=scale, occlusion=occ, seed=int(seed), degrade=model)
                for i, p in enumerate(pos):
                    # a motion-blurred camera: the dither's speed (a * omega = 400 px/s) in a direction drawn per
                    # frame, as the dither turns the robot's velocity around the circle
                    vel = None
                    if model is not None:
                        ang = float(vel_rng.uniform(0.0, 2.0 * np.pi))
                        vel = (DITHER_SPEED_PX_S * np.cos(ang), DITHER_SPEED_PX_S * np.sin(ang))
                    frames.append(cam.render((float(p[0]), float(p[1])), 1000 * int(seed) + i, velocity_px_s=vel))
                    truth.append(p)
    return frames, np.asarray(truth, dtype=float)


# ------------------------------------------------------------------ calibration


@dataclass(frozen=True)
class ThresholdCalibration:
    """A calibrated threshold and what was measured. Rates are fractions of frames."""

    kind: str
    threshold: float
    target_fpr: float
    fpr_calibration: float  # robot-free calibration half, at the threshold
    fpr_heldout: float  # robot-free held-out half, at the threshold
    fpr_heldout_by_family: dict[str, float]
    fpr_uncalibrated: float  # all robot-free frames, at UNCALIBRATED_THRESHOLD
    miss_rate: float  # robot frames whose best box scores below the threshold
    miss_rate_uncalibrated: float
    n_robot_free: int
    n_robot: int
    max_robot_free_score: float
    min_robot_score: float
    extra: dict[str, Any] = field(default_factory=dict)

    def to_dict(self) -> dict:
        return asdict(self)


def _best_scores(detector, frames: list[np.ndarray]) -> np.ndarray:
    return _best_boxes(detector, frames)[0]


def calibrate_score_threshold(kind: str, *, model_path: str | Path | None = None, target_fpr: float = 0.01,
                              max_miss_rate: float = 0.01, seed: int = 0, threads: int = 1) -> ThresholdCalibration:
    """Calibrate the score threshold of detector ``kind`` (see the module doc): the smallest
    threshold with at most ``target_fpr`` false positives on the calibration half of the
    robot-free frames, lowered if needed so that at most ``max_miss_rate`` of the robot frames
    lose their detection (a missed frame costs the loop a dead-reckoned step; a false positive on
    a robot-free frame is rarer in the loop, where the robot is in view). Never below 0.25."""
    from sourceseek.errors import ConfigError
    from sourceseek.perception.detectors import load_detector

    if not 0.0 <= float(target_fpr) < 1.0:
        raise ConfigError("target_fpr", f"must be in [0, 1), got {target_fpr!r}", "use e.g. 0.01")
    det = load_detector(kind, model_path=model_path, threads=threads, conf_threshold=0.02)  # see every candidate
    shape = (*det.input_shape, 3)
    fams = {f: _best_scores(det, fr) for f, fr in robot_free_frames(shape, seed=seed,
                                                                     scale=det.render_scale).items()}
    split = {f: np.random.default_rng([int(seed), i]).random(len(s)) < 0.5 for i, (f, s) in enumerate(fams.items())}
    calib = np.concatenate([s[split[f]] for f, s in fams.items()])
    held = {f: s[~split[f]] for f, s in fams.items()}
    robot, _ = robot_frames(n_per_condition=25, seed=seed + 1, scale=det.render_scale)
    rob = _best_scores(det, robot)
    # the smallest threshold above a (1 - target_fpr) share of the calibration half's best boxes ...
    k = int(np.floor(target_fpr * calib.size))
    top = np.sort(calib)[::-1]
    t_fpr = float(np.ceil(np.nextafter(top[k], 1.0) * 1000) / 1000) if k < top.size else 0.0
    # ... unless it would miss more than max_miss_rate of the robots: then the largest one that does not
    m = int(np.floor(max_miss_rate * rob.size))
    t_miss = float(np.floor(np.sort(rob)[m] * 1000) / 1000)
    t = max(UNCALIBRATED_THRESHOLD, min(t_fpr, t_miss))
    bound = "target_fpr" if t == t_fpr else "max_miss_rate" if t == t_miss else "uncalibrated floor"
    allfree = np.concatenate(list(fams.values()))
    heldall = np.concatenate(list(held.values()))
    return ThresholdCalibration(
        kind=kind, threshold=t, target_fpr=float(target_fpr),
        fpr_calibration=float(np.mean(calib >= t)), fpr_heldout=float(np.mean(heldall >= t)),
        fpr_heldout_by_family={f: float(np.mean(s >= t)) if s.size else 0.0 for f, s in held.items()},
        fpr_uncalibrated=float(np.mean(allfree >= UNCALIBRATED_THRESHOLD)),
        miss_rate=float(np.mean(rob < t)), miss_rate_uncalibrated=float(np.mean(rob < UNCALIBRATED_THRESHOLD)),
        n_robot_free=int(allfree.size), n_robot=int(rob.size), max_robot_free_score=float(allfree.max()),
        min_robot_score=float(rob.min()),
        extra={"seed": int(seed), "model": str(det.model_path), "max_miss_rate": float(max_miss_rate),
               "bound_by": bound, "threshold_for_target_fpr": t_fpr, "threshold_for_max_miss_rate": t_miss})


def write_thresholds(calibrations: list[ThresholdCalibration], models_dir: str | Path) -> Path:
    """Store calibrations in ``models_dir/score_thresholds.json`` (keyed by model file, with its hash)."""
    models_dir = Path(models_dir)
    path = models_dir / THRESHOLDS_FILE
    table = read_thresholds(path)
    for c in calibrations:
        model = Path(c.extra["model"])
        table[model.name] = _table_entry(c, model)
    atomic_write_json(path, table)
    return path


def _table_entry(c, model: Path, **extra) -> dict:
    """A ``score_thresholds.json`` entry for calibration ``c`` of the model file ``model``."""
    return {"threshold": c.threshold, "sha256": model_sha256(model), "size": model.stat().st_size,
            "calibrated": time.strftime("%Y-%m-%d"), **extra,
            "measured": {**c.to_dict(), "extra": {**c.extra, "model": model.name}}}


# ------------------------------------------------------------------ a user's own scene

DITHER_SPEED_PX_S = 400.0
"""The robot's speed under the paper's dither, a * omega (px/s): the motion blur of the scene calibration frames."""

SCENE_GROSS_PX = 2.0
"""A scene-calibration frame whose best box is more than this (map px) off is a wrong estimate (Table 1's
gross error)."""


@dataclass(frozen=True)
class SceneCalibration:
    """A threshold calibrated on labelled robot frames of a scene (:func:`calibrate_scene_threshold`).
    Rates are fractions of the held-out robot frames: at the scene threshold and at the model's stored one."""

    kind: str
    threshold: float
    stored_threshold: float
    max_gross_rate: float
    backgrounds: tuple[str, ...]
    degrade: str
    miss_rate: float
    gross_rate: float
    miss_rate_stored: float
    gross_rate_stored: float
    n_calibration: int
    n_heldout: int
    extra: dict[str, Any] = field(default_factory=dict)

    def to_dict(self) -> dict:
        d = asdict(self)
        d["backgrounds"] = list(self.backgrounds)
        return d


def _best_boxes(detector, frames, truth=None) -> tuple[np.ndarray, np.ndarray]:
    """Each frame's best box: (score, error in map px against ``truth`` (N, 2); inf without truth); no box: (0, inf)."""
    score, err = np.zeros(len(frames)), np.full(len(frames), np.inf)
    for i, f in enumerate(frames):
        d = detector.detect(f).detections
        j = d.best()
        if j is not None:
            score[i] = float(d.confidence[j])
            if truth is not None:
                err[i] = float(np.hypot(*(np.asarray(d.centers_px[j], float) - truth[i])))
    return score, err


def _rates(score: np.ndarray, err: np.ndarray, t: float) -> tuple[float, float]:
    """(miss rate, gross rate) over all frames at threshold ``t``: the best box kept iff its score >= t."""
    kept = score >= t
    return float(np.mean(~kept)), float(np.mean(kept & (err > SCENE_GROSS_PX)))


def scene_threshold(score: np.ndarray, err: np.ndarray, max_gross_rate: float) -> float:
    """The smallest threshold (>= 0.25, a candidate score rounded down to 0.001) at which at most
    ``max_gross_rate`` of the frames keep a best box more than :data:`SCENE_GROSS_PX` off. ``score``, ``err``:
    each frame's best box (score, error px; no box: 0, inf). Gross errors only fall as the threshold rises (a
    frame keeps its best box or loses it) and misses only grow, so the smallest admissible candidate keeps the
    most estimates. 1.0 where even the highest candidate is not admissible."""
    score, err = np.asarray(score, float), np.asarray(err, float)
    for cand in np.unique(np.concatenate([[UNCALIBRATED_THRESHOLD], score[score >= UNCALIBRATED_THRESHOLD]])):
        t = max(UNCALIBRATED_THRESHOLD, float(np.floor(float(cand) * 1000) / 1000))
        if _rates(score, err, t)[1] <= max_gross_rate:
            return t
    return 1.0


def calibrate_scene_threshold(kind: str, *, backgrounds, model_path: str | Path | None = None,
                              degrade: str = "harsh", max_gross_rate: float = 0.0, n_per_condition: int = 100,
                              seed: int = 0, threads: int = 1) -> SceneCalibration:
    """The score threshold of detector ``kind`` for a scene (see the module doc): robot frames rendered on
    ``backgrounds`` (shipped names or image files; clean, occluded and, if given, under ``degrade``), every
    candidate box scored; the threshold is the smallest at which at most ``max_gross_rate`` of the
    calibration half gives an estimate more than 2 px off (never below 0.25). Measured on the other half,
    beside the model's stored threshold."""
    from sourceseek.errors import ConfigError
    from sourceseek.perception.detectors import load_detector

    if isinstance(backgrounds, str) or not backgrounds:
        raise ConfigError("backgrounds", f"need one or more backgrounds (names or image files), got {backgrounds!r}",
                          "pass --backgrounds FILE (repeat or comma-separate for several)")
    if not 0.0 <= float(max_gross_rate) < 1.0:
        raise ConfigError("max_gross_rate", f"must be in [0, 1), got {max_gross_rate!r}", "use e.g. 0.01")
    if isinstance(n_per_condition, bool) or int(n_per_condition) != n_per_condition or n_per_condition < 4:
        raise ConfigError("n_per_condition", f"must be an integer >= 4, got {n_per_condition!r}", "use e.g. 40")
    stored = load_detector(kind, model_path=model_path, threads=threads)
    det = load_detector(kind, model_path=model_path, threads=threads, conf_threshold=0.02)  # see every candidate
    frames, truth = robot_frames(n_per_condition=int(n_per_condition), seed=int(seed) + 1, scale=det.render_scale,
                                 backgrounds=tuple(str(b) for b in backgrounds), degrade=degrade)
    score, err = _best_boxes(det, frames, truth)
    cal = np.random.default_rng([int(seed), 0x5CE7E]).random(len(score)) < 0.5
    t = scene_threshold(score[cal], err[cal], max_gross_rate)
    miss, gross = _rates(score[~cal], err[~cal], t)
    miss_s, gross_s = _rates(score[~cal], err[~cal], float(stored.conf_threshold))
    from sourceseek.world.camera_model import parse_degrade

    return SceneCalibration(
        kind=kind, threshold=t, stored_threshold=float(stored.conf_threshold), max_gross_rate=float(max_gross_rate),
        backgrounds=tuple(str(b) for b in backgrounds), degrade=parse_degrade(degrade).to_text(),
        miss_rate=miss, gross_rate=gross, miss_rate_stored=miss_s, gross_rate_stored=gross_s,
        n_calibration=int(cal.sum()), n_heldout=int((~cal).sum()),
        extra={"seed": int(seed), "model": str(det.model_path), "n_per_condition": int(n_per_condition),
               "gross_px": SCENE_GROSS_PX})


def write_scene_models(calibrations: list[SceneCalibration], out: str | Path, *,
                       models_dir: str | Path | None = None) -> Path:
    """A models folder for ``--models-dir``: the detectors and the ECA of ``models_dir`` (default: the shipped
    ones; hard-linked where the file system allows, else copied) with ``score_thresholds.json`` holding the
    scene thresholds. Returns the thresholds file."""
    import os
    import shutil

    from sourceseek.perception.estimators import _eca_path, detector_model_path

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    srcs = [detector_model_path(k, models_dir) for k in ("yolo", "rtdetr")] + [_eca_path(models_dir, None)]
    for src in srcs:
        dst = out / src.name
        if dst.exists() and dst.stat().st_size == src.stat().st_size and model_sha256(dst) == model_sha256(src):
            continue
        tmp = out / f".{src.name}.tmp"
        tmp.unlink(missing_ok=True)
        try:
            os.link(src, tmp)
        except OSError:
            shutil.copy2(src, tmp)
        os.replace(tmp, dst)
        card = src.with_suffix(".md")
        if card.is_file():
            shutil.copy2(card, out / card.name)
    path = out / THRESHOLDS_FILE
    table = read_thresholds(path)
    for c in calibrations:
        model = out / Path(c.extra["model"]).name
        table[model.name] = _table_entry(c, model, scene=True)
    atomic_write_json(path, table)
    return path


SCENE_ECA_FOLDER = "eca_training"
"""Subfolder of a scene models folder where :func:`train_scene_eca` keeps its frames, labels and checkpoint
(so a rerun resumes)."""


def train_scene_eca(out: str | Path, *, backgrounds, n_frames: int = 4000, seed: int = 0, epochs: int = 30,
                    extra_ms: float | None = None, px_per_ms: float | None = None, progress: bool = False,
                    log=print) -> dict:
    """Retrain the ECA for the user's scene and install it in the scene models folder ``out`` (written by
    :func:`write_scene_models`): frames rendered on ``backgrounds`` only (half through one camera degradation
    at a random level up to harsh, as the shipped ECA's; occlusions test-time only), labelled with the
    detectors **and scene thresholds of ``out``** by the same benefit-against-cost rule at the paper's price
    (:class:`~sourceseek.perception.eca_training.OracleRule`), its threshold chosen on held-out frames of the
    scene (``extra_ms``: RT-DETR's extra ms per frame for the margin, None: measured while labelling;
    ``px_per_ms``: the price of a millisecond, None: the rule's default, the paper's 0.016 px/ms).
    ``out/eca.onnx`` and ``out/eca.md`` are replaced atomically (a hard link to the shipped ECA is
    replaced, never written through). Returns the training metrics (``metrics.json`` of
    ``out/eca_training``)."""
    import shutil

    from sourceseek.errors import ConfigError
    from sourceseek.io import atomic_write_with
    from sourceseek.perception.eca_training import OracleRule, train_eca

    out = Path(out)
    if not (out / THRESHOLDS_FILE).is_file():
        raise ConfigError("out", f"{out} has no {THRESHOLDS_FILE}: not a scene models folder",
                          f"write it first (write_scene_models, or `sourceseek calibrate --backgrounds FILE --out {out}`)")
    res = train_eca(out=out / SCENE_ECA_FOLDER, models_dir=out, backgrounds=tuple(str(b) for b in backgrounds),
                    n_frames=int(n_frames), seed=int(seed), epochs=int(epochs), progress=progress, log=log,
                    rule=OracleRule(extra_ms=extra_ms, **({} if px_per_ms is None else {"px_per_ms": px_per_ms})))
    for src in (res.onnx_path, res.card_path):
        atomic_write_with(out / src.name, lambda p, src=src: shutil.copyfile(src, p))
    return res.metrics
