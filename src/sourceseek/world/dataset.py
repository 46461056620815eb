"""Labelled training datasets T = {(p_i, theta_i)} in YOLO format, ready for ultralytics.

Layout written by :func:`export_dataset` under ``out_dir``::

    images/{train,val,test}/NNNNNN.png   rendered frames (H*scale x W*scale RGB)
    labels/{train,val,test}/NNNNNN.txt   "0 xc yc w h" (class 0 = robot), normalised to the image
    data.yaml                            ultralytics dataset file (absolute ``path:``)
    manifest.csv                         one row per image (see MANIFEST_COLUMNS)
    config.json                          the export settings (a resumed export must match them)

Labels: the box centre is the true robot position p (map px, sub-pixel) divided by the map
size, i.e. ``xc = x / map.width``, ``yc = y / map.height``; normalised coordinates are the
same in the rendered image at any scale. The box size is the sprite's fixed extent
(:attr:`SpriteGeometry.box_wh`, 5 x 3 map px for the default 4 px robot). Positions are
sampled so that the whole box lies inside the map (:mod:`.sampling`).

Every image i is a pure function of (seed, i, settings): position, background, split,
noise and frame index are drawn from a plan built from the seed, so a rerun with the same
arguments writes byte-identical files, and an interrupted export resumes (files already
present and decodable with the right size are kept, not rewritten). Files are written
atomically (temp file + ``os.replace``).
"""

from __future__ import annotations

import csv
import io
import json
import math
import sys
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Sequence

import numpy as np
from PIL import Image

from sourceseek.config import PAPER_BACKGROUNDS
from sourceseek.io import atomic_write_bytes, check_output_folder, output_folder
from sourceseek.limits import check_disk, check_memory

from .camera_levels import DegradeMix
from .camera_model import CameraModel, parse_degrade
from .complexity import frame_complexity
from .disturbances import NoiseRange, NoiseSpec, OcclusionSpec, apply_noise, is_whole_number
from .render import Camera
from .sampling import sample_positions
from .scenario import Scenario, ScenarioError, paper_scenario

__all__ = ["export_dataset", "read_manifest", "read_label", "DatasetSummary", "MANIFEST_COLUMNS",
           "DEFAULT_TRAIN_NOISE", "PAPER_BACKGROUNDS"]

DEFAULT_TRAIN_NOISE = NoiseRange()
SPLITS = ("train", "val", "test")

MANIFEST_COLUMNS = [
    "index", "file", "label_file", "split", "x_px", "y_px", "box_w_px", "box_h_px", "position_kind",
    "background", "scale", "image_width", "image_height", "frame_index",
    "noise_gaussian_std", "noise_salt_pepper", "noise_blur_sigma_px", "noise_brightness", "noise_contrast",
    "occlusion", "occlusion_count", "occlusion_radius_px", "occlusion_opacity", "occlusion_intensity",
    "n_bubbles", "occluded_fraction", "texture_energy_local", "texture_energy_global", "robot_contrast",
    "complexity_score", "camera_model",
]


@dataclass(frozen=True)
class DatasetSummary:
    out_dir: Path
    n_images: int
    n_written: int
    n_skipped: int
    per_split: dict
    data_yaml: Path
    manifest: Path


def _png_bytes(img: np.ndarray) -> bytes:
    buf = io.BytesIO()
    Image.fromarray(img).save(buf, format="PNG", compress_level=3)
    return buf.getvalue()


def _valid_png(path: Path, shape) -> bool:
    try:
        with Image.open(path) as im:
            if im.size != (shape[1], shape[0]) or im.mode != "RGB":
                return False
            im.load()
        return True
    except Exception:  # noqa: BLE001 - any failure means "rewrite it"
        return False


def _fmt(v: float) -> str:
    return repr(float(v))


def read_label(path: str | Path, *, map_width: float, map_height: float) -> tuple[int, float, float, float, float]:
    """Read one YOLO label file; returns (class, x_px, y_px, w_px, h_px) in map pixels."""
    parts = Path(path).read_text(encoding="utf-8").split()
    if len(parts) != 5:
        raise ValueError(f"{path}: expected 'class xc yc w h', got {parts!r}")
    c, xc, yc, w, h = int(parts[0]), *map(float, parts[1:])
    return c, xc * map_width, yc * map_height, w * map_width, h * map_height


def read_manifest(out_dir: str | Path) -> list[dict]:
    """The manifest rows as dicts (numbers parsed to float/int)."""
    path = Path(out_dir) / "manifest.csv"
    rows = []
    with open(path, newline="", encoding="utf-8") as fh:
        for r in csv.DictReader(fh):
            out = {}
            for k, v in r.items():
                if k in ("index", "scale", "image_width", "image_height", "frame_index", "n_bubbles",
                         "occlusion_count"):
                    out[k] = int(v)
                elif k in ("file", "label_file", "split", "position_kind", "background", "occlusion", "camera_model"):
                    out[k] = v
                else:
                    out[k] = float(v)
            rows.append(out)
    return rows


def _check_splits(splits) -> tuple[float, float, float]:
    try:
        s = tuple(float(x) for x in splits)
    except (TypeError, ValueError):
        raise ScenarioError("splits", f"expected three fractions (train, val, test), got {splits!r}",
                            "use e.g. (0.8, 0.1, 0.1)") from None
    if len(s) != 3 or any(not math.isfinite(x) or x < 0 for x in s) or abs(sum(s) - 1.0) > 1e-6:
        raise ScenarioError("splits", f"expected three non-negative fractions summing to 1, got {splits!r}",
                            "use e.g. (0.8, 0.1, 0.1)")
    return s


def _split_of(n: int, splits, rng) -> np.ndarray:
    counts = [int(math.floor(n * f)) for f in splits]
    counts[0] += n - sum(counts)
    labels = np.array(sum(([SPLITS[k]] * counts[k] for k in range(3)), []))
    return labels[rng.permutation(n)]


def _noise_label(noise) -> str:
    if noise is None:
        return "none"
    return type(noise).__name__ + json.dumps(asdict(noise), sort_keys=True)


def export_dataset(out_dir: str | Path, *, n: int = 2000, backgrounds: Sequence | None = None, scale: int = 2,
                   occlusion: OcclusionSpec | None = None,
                   noise: NoiseSpec | NoiseRange | None = DEFAULT_TRAIN_NOISE, seed: int = 0,
                   trajectory_fraction: float = 0.3, trajectory_points=None,
                   splits: Sequence[float] = (0.8, 0.1, 0.1), scenario: Scenario | None = None,
                   progress: bool = True, frame_index_range: int = 100_000, degrade=None,
                   force: bool = False, negatives: int = 0) -> DatasetSummary:
    """Write a YOLO-format dataset of ``n`` rendered frames (see the module doc for the layout).

    backgrounds: shipped names and/or image paths, cycled over the images in a seeded random
      order (default: the paper's four, ``PAPER_BACKGROUNDS``).
    scale: render scale (labels stay in map px, normalised).
    occlusion: :class:`OcclusionSpec` or None (the paper's training set has none; default off).
      Each image gets a random frame index in [0, frame_index_range), so the bubbles differ.
    noise: a fixed :class:`NoiseSpec`, a per-image random :class:`NoiseRange` (default: mild
      camera noise, ``DEFAULT_TRAIN_NOISE``), or None.
    trajectory_fraction / trajectory_points: see :func:`sample_positions`.
    splits: (train, val, test) fractions, summing to 1.
    degrade: a :class:`~sourceseek.world.camera_model.CameraModel` applied to every image (seeded by
      ``seed`` and the image's frame index; motion blur at the dither's speed in a seeded
      direction), a :class:`~sourceseek.world.camera_levels.DegradeMix` (a seeded camera model
      per image, e.g. random effects and levels for training), or None. Not combinable with
      ``noise`` (pass ``noise=None``). The manifest's ``camera_model`` column gives each image's.
    force: write into a folder holding files the export does not write (see :func:`sourceseek.io.output_folder`).
    negatives: extra images without the robot (hard negatives: the scene, its backgrounds and camera
      models, nothing to find), with empty label files; indices n .. n + negatives - 1, their own
      seeded plan (the first n images are the same as without them). Manifest: position NaN,
      ``position_kind`` "none".

    Every option is checked (positions planned, memory and disk estimated) before anything is
    written; the folder is claimed for the export (locked) and ``data.yaml`` is written last.
    """
    if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 1:
        raise ScenarioError("n", f"the number of images must be a positive integer, got {n!r}",
                            "ask for at least one image, e.g. --n 2000")
    n = int(n)
    if isinstance(negatives, bool) or not isinstance(negatives, (int, np.integer)) or negatives < 0:
        raise ScenarioError("negatives", f"the number of robot-free images must be an integer >= 0, got {negatives!r}",
                            "ask for e.g. --negatives 300 (or 0)")
    negatives = int(negatives)
    if not is_whole_number(frame_index_range) or frame_index_range < 1:
        raise ScenarioError("frame_index_range", f"the frame indices are drawn from [0, frame_index_range), which "
                            f"needs an integer >= 1, got {frame_index_range!r}",
                            "use e.g. 100000 (the default), or 1 for frame index 0 on every image")
    frame_index_range = int(frame_index_range)
    splits = _check_splits(splits)
    scenario = paper_scenario() if scenario is None else scenario
    bgs = list(PAPER_BACKGROUNDS if backgrounds is None else backgrounds)
    if not bgs:
        raise ScenarioError("backgrounds", "the list of backgrounds is empty", "name at least one background")
    if noise is not None and not isinstance(noise, (NoiseSpec, NoiseRange)):
        raise ScenarioError("noise", f"expected a NoiseSpec, a NoiseRange or None, got {noise!r}",
                            "pass NoiseSpec(...) or NoiseRange(...)")
    mix = degrade if isinstance(degrade, DegradeMix) else None
    if mix is not None:
        degrade = None
    elif degrade is not None and not isinstance(degrade, CameraModel):
        raise ScenarioError("degrade", f"expected a CameraModel, a DegradeMix or None, got {degrade!r}",
                            "pass parse_degrade('mild') or parse_degrade_mix('random')")
    if degrade is not None and degrade.is_identity:
        degrade = None
    if mix is not None and noise is not None:
        raise ScenarioError("noise", "a fixed/random NoiseSpec and a camera-model mixture (degrade_mix) are both set",
                            "pass noise=None and put the sensor noise in the camera models")
    if degrade is not None and noise is not None:
        raise ScenarioError("noise", "a fixed/random NoiseSpec and a camera model (degrade) are both set",
                            "pass noise=None and put the sensor noise in the camera model")
    out = Path(out_dir).expanduser().resolve()
    check_output_folder(out, create=False)  # --out first: a file or a read-only place is refused now
    # cameras (validates every background before anything is written)
    cams = [Camera(scenario, background=b, scale=scale, occlusion=occlusion, noise=None, seed=seed, degrade=degrade)
            for b in bgs]
    mix_of = (mix.plan(n, seed) + mix.plan(negatives, seed + 0x4E6) if negatives else mix.plan(n, seed)) \
        if mix is not None else None
    mix_models = {t: parse_degrade(t, field_name="degrade_mix") for t in sorted(set(mix_of or ()))}
    bg_names = [c.background_name for c in cams]
    shape = cams[0].image_shape
    box_w, box_h = cams[0].label_box_wh_px
    W, H = scenario.map.width, scenario.map.height

    # ---- every option is checked before anything is written: a refused call leaves the folder as it was
    if progress and n >= 100_000:
        print(f"dataset: planning {n:,} positions ...", file=sys.stderr, flush=True)
    check_memory("n", (n + negatives) * _ROW_BYTES, f"the manifest of {n:,} images", "lower n, or export in several folders")
    positions, kinds = sample_positions(scenario, n, seed=seed, trajectory_fraction=trajectory_fraction,
                                        trajectory_points=trajectory_points)
    # (after sample_positions, which checks the trajectory options this reads)
    config = {
        "format": "sourceseek-dataset-1", "n": n, "backgrounds": bg_names, "scale": int(scale), "seed": int(seed),
        "occlusion": None if occlusion is None else asdict(occlusion), "noise": _noise_label(noise),
        "trajectory_fraction": float(trajectory_fraction),
        "trajectory_points": None if trajectory_points is None else
        float(np.asarray(trajectory_points, dtype=float).sum()),
        "splits": list(splits),
        **({"negatives": negatives} if negatives else {}),
        **({} if degrade is None else {"degrade": degrade.to_text()}),
        **({} if mix is None else {"degrade_mix": mix.text}),
        "scene": {**{k: v for k, v in scenario.to_dict().items() if k in ("map", "obstacle", "source")},
                  "robot_size_px": scenario.robot.size_px}, "frame_index_range": int(frame_index_range),
    }
    png = len(_png_bytes(cams[0].render((float(positions[0, 0]), float(positions[0, 1])), 0)))
    check_disk("n", out, (n + negatives) * (png + 600), f"{n:,} images of about {png / 1024:.0f} KB",
               "lower n or free disk space")
    cfg_path = out / "config.json"
    if cfg_path.is_file():
        try:
            old = json.loads(cfg_path.read_text(encoding="utf-8"))
        except (OSError, json.JSONDecodeError):
            old = None
        new = json.loads(json.dumps(config))
        if old != new:
            keys = sorted(k for k in set(new) | set(old or {}) if (old or {}).get(k) != new.get(k))
            raise ScenarioError("out", f"{out} already holds a dataset made with other settings "
                                f"(differing: {', '.join(keys)})",
                                "use a new output folder, or the same settings to resume")
    with output_folder(out, command="dataset", outputs=DATASET_OUTPUTS, resumable=True,
                       fresh=("manifest.csv", "data.yaml"), force=force, marker="data.yaml"):
        atomic_write_bytes(cfg_path, json.dumps(config, indent=1).encode())
        return _render_all(out, n=n, cams=cams, bg_names=bg_names, shape=shape, box_wh=(box_w, box_h),
                           scenario=scenario, positions=positions, kinds=kinds, splits=splits, noise=noise,
                           seed=seed, frame_index_range=frame_index_range, progress=progress,
                           mix_of=mix_of, mix_models=mix_models, occlusion=occlusion, negatives=negatives)


@dataclass(frozen=True)
class _NoRobotComplexity:  # the complexity columns of a robot-free image
    n_bubbles: int = 0
    occluded_fraction: float = math.nan
    texture_energy_local: float = math.nan
    texture_energy_global: float = math.nan
    robot_contrast: float = math.nan
    score: float = math.nan


_NO_COMPLEXITY = _NoRobotComplexity()

DATASET_OUTPUTS = ("images", "labels", "manifest.csv", "data.yaml", "config.json")
"""Everything :func:`export_dataset` writes; ``data.yaml`` goes last (the completeness marker)."""
_ROW_BYTES = 3000  # memory per manifest row while the export runs (30 formatted fields: 2.7 KB by tracemalloc)


def _render_all(out: Path, *, n, cams, bg_names, shape, box_wh, scenario, positions, kinds, splits, noise, seed,
                frame_index_range, progress, mix_of=None, mix_models=None, occlusion=None,
                negatives=0) -> "DatasetSummary":
    box_w, box_h = box_wh
    W, H = scenario.map.width, scenario.map.height
    plan_rng = np.random.default_rng([int(seed) & 0xFFFFFFFF, 0xDA7A])
    split_of = _split_of(n, splits, plan_rng)
    bg_of = plan_rng.permutation(np.arange(n) % len(cams))
    frame_of = plan_rng.integers(0, frame_index_range, n)
    if negatives:  # robot-free images: their own plan, so that the first n images do not change
        neg_rng = np.random.default_rng([int(seed) & 0xFFFFFFFF, 0x4E6A])
        split_of = np.concatenate([split_of, _split_of(negatives, splits, neg_rng)])
        bg_of = np.concatenate([bg_of, neg_rng.permutation(np.arange(negatives) % len(cams))])
        frame_of = np.concatenate([frame_of, neg_rng.integers(0, frame_index_range, negatives)])
        positions = np.concatenate([positions, np.full((negatives, 2), np.nan)])
        kinds = np.concatenate([np.asarray(kinds, dtype=object), np.array(["none"] * negatives, dtype=object)])
    n_pos, n = n, n + negatives
    noise_rng_plan = np.random.default_rng([int(seed) & 0xFFFFFFFF, 0x9015])
    if isinstance(noise, NoiseRange):
        noise_of = [noise.sample(noise_rng_plan) for _ in range(n)]
    else:
        noise_of = [noise if noise is not None else NoiseSpec()] * n

    # with a camera-model mixture, images are rendered grouped by (background, camera model), so that
    # only one such camera is alive at a time; the files and the manifest do not depend on the order
    order = (range(n) if mix_of is None else
             sorted(range(n), key=lambda i: (int(bg_of[i]), mix_of[i], i)))
    mix_cam_key, mix_cam = None, None
    rows = [None] * n
    written = skipped = 0
    per_split = {s: 0 for s in SPLITS}
    bar = None
    if progress:
        from rich.progress import (BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn,
                                   TimeRemainingColumn)

        bar = Progress(TextColumn("[bold]dataset[/]"), BarColumn(), MofNCompleteColumn(),
                       TextColumn("{task.fields[rate]:>7} img/s"), TimeElapsedColumn(), TimeRemainingColumn())
        bar.start()
        task = bar.add_task("render", total=n, rate="")
    import time

    t0 = time.perf_counter()
    try:
        for done_count, i in enumerate(order):
            split = str(split_of[i])
            cam = cams[int(bg_of[i])]
            if mix_of is not None:
                key = (int(bg_of[i]), mix_of[i])
                if key != mix_cam_key:
                    model = mix_models[mix_of[i]]
                    mix_cam_key = key
                    mix_cam = Camera(scenario, background=cam.background, scale=cam.scale, occlusion=occlusion,
                                     noise=None, seed=seed, degrade=None if model.is_identity else model)
                cam = mix_cam
            p = (float(positions[i, 0]), float(positions[i, 1]))
            fi = int(frame_of[i])
            nz = noise_of[i]
            name = f"{i:06d}"
            img_rel = f"images/{split}/{name}.png"
            lab_rel = f"labels/{split}/{name}.txt"
            img_path, lab_path = out / img_rel, out / lab_rel
            robot = i < n_pos
            if not robot:
                p = None
            label = f"0 {p[0] / W:.12f} {p[1] / H:.12f} {box_w / W:.12f} {box_h / H:.12f}\n" if robot else ""
            clean = cam.render(p, fi, disturbed=False)
            cx = frame_complexity(cam, p, fi, noise=nz, clean_image=clean) if robot else _NO_COMPLEXITY
            done = (img_path.exists() and lab_path.exists() and _valid_png(img_path, shape)
                    and lab_path.read_text(encoding="utf-8") == label)
            if done:
                skipped += 1
            else:
                img = cam.render(p, fi) if (cam.occlusion is not None or cam.degrade is not None) else clean
                if not nz.is_identity:
                    f = apply_noise(img.astype(np.float32), nz, np.random.default_rng([int(seed) & 0xFFFFFFFF, 0x9015E, i]), cam.scale)
                    img = (np.clip(f, 0.0, 255.0) + 0.5).astype(np.uint8)
                atomic_write_bytes(img_path, _png_bytes(img))
                atomic_write_bytes(lab_path, label.encode())
                written += 1
            per_split[split] += 1
            occ = cam.occlusion
            # the legacy noise's settings; NaN under a camera model that degrades the image (it excludes the legacy
            # noise, and its effects are not in these units: see the camera_model column)
            nzc = (dict.fromkeys(("gaussian_std", "salt_pepper", "blur_sigma_px", "brightness", "contrast"), math.nan)
                   if cam.degrade is not None and cam.degrade.has_image_effects else asdict(nz))
            rows[i] = ({
                "index": i, "file": img_rel, "label_file": lab_rel, "split": split,
                "x_px": _fmt(p[0] if robot else math.nan), "y_px": _fmt(p[1] if robot else math.nan), "box_w_px": _fmt(box_w), "box_h_px": _fmt(box_h),
                "position_kind": str(kinds[i]), "background": bg_names[int(bg_of[i])], "scale": cam.scale,
                "image_width": shape[1], "image_height": shape[0], "frame_index": fi,
                "noise_gaussian_std": _fmt(nzc["gaussian_std"]), "noise_salt_pepper": _fmt(nzc["salt_pepper"]),
                "noise_blur_sigma_px": _fmt(nzc["blur_sigma_px"]), "noise_brightness": _fmt(nzc["brightness"]),
                "noise_contrast": _fmt(nzc["contrast"]),
                "occlusion": "on" if occ is not None else "off",
                "occlusion_count": occ.count if occ else 0,
                "occlusion_radius_px": _fmt(occ.radius_px if occ else 0.0),
                "occlusion_opacity": _fmt(occ.opacity if occ else 0.0),
                "occlusion_intensity": _fmt(occ.intensity if occ else 0.0),
                "n_bubbles": cx.n_bubbles, "occluded_fraction": _fmt(cx.occluded_fraction),
                "texture_energy_local": _fmt(cx.texture_energy_local),
                "texture_energy_global": _fmt(cx.texture_energy_global),
                "robot_contrast": _fmt(cx.robot_contrast), "complexity_score": _fmt(cx.score),
                "camera_model": (mix_of[i] if mix_of is not None else
                                 cam.degrade.to_text() if cam.degrade is not None else "none"),
            })
            if bar is not None and (done_count % 25 == 0 or done_count == n - 1):
                el = time.perf_counter() - t0
                bar.update(task, completed=done_count + 1, rate=f"{(done_count + 1) / el:.0f}" if el > 0 else "")
    finally:
        if bar is not None:
            bar.stop()

    buf = io.StringIO()
    wr = csv.DictWriter(buf, fieldnames=MANIFEST_COLUMNS, lineterminator="\n")
    wr.writeheader()
    wr.writerows(rows)
    manifest = out / "manifest.csv"
    atomic_write_bytes(manifest, buf.getvalue().encode())
    yaml = (f"# written by sourceseek dataset (seed {seed}, {n} images)\n"
            f"path: {json.dumps(str(out))}\ntrain: images/train\nval: images/val\ntest: images/test\n"
            f"nc: 1\nnames:\n  0: robot\n")
    data_yaml = out / "data.yaml"
    atomic_write_bytes(data_yaml, yaml.encode())
    return DatasetSummary(out_dir=out, n_images=n, n_written=written, n_skipped=skipped, per_split=per_split,
                          data_yaml=data_yaml, manifest=manifest)
