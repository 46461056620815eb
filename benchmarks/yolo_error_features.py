#!/usr/bin/env python
"""Does YOLOv10's own output tell where it is wrong? (docs/perception.md, session 8.)

Re-renders the degraded frames of ``sourceseek evaluate``'s Table 1 (every regime but clean and occluded, the
paper's four backgrounds, ``--frames`` per condition, the test seed and its per-condition derivation: the same
positions as ``benchmarks/perception_table1.md``), runs the shipped YOLOv10 and RT-DETR on each, and from
YOLOv10's dense head computes per frame: the best score, the number of candidates fused into the kept box, their
score-weighted spread in x and y (input px), the mean box width and height, the total score mass, the best
competing score (candidates not fused into it) and the stride-8 grid phase in x. It prints each feature's Spearman
correlation with YOLOv10's squared error, then the RMSE (map px) of escalating a share of the frames to RT-DETR and
fusing the two estimates there (equal weights; YOLOv10's misses always escalate), the frames picked by the lowest
best score against the same share picked at random.

Usage: ``python benchmarks/yolo_error_features.py [--frames 20]`` (~1 min on one core).
"""

from __future__ import annotations

import argparse
import os

os.environ.setdefault("OMP_NUM_THREADS", "1")

import numpy as np  # noqa: E402
from scipy.stats import spearmanr  # noqa: E402

from sourceseek.config import EVAL_SEED  # noqa: E402
from sourceseek.perception.detectors import _iou_one, load_detector  # noqa: E402
from sourceseek.perception.evaluate import _condition_name, condition_seed, render_condition  # noqa: E402
from sourceseek.perception.regimes import default_regimes  # noqa: E402

BACKGROUNDS = ("grassland", "cracked_land", "ocean1", "ocean2")
FEATURES = ("best score", "candidates fused", "spread x", "spread y", "box width", "box height", "score mass",
            "best competing score", "grid phase x")


def dense_features(det, out: np.ndarray) -> list[float]:
    """The features of one frame's dense-head output (4 + nc, anchors), NaN where no box passes the threshold."""
    cls_scores = out[4:]
    cls = np.argmax(cls_scores, axis=0)
    score = cls_scores[cls, np.arange(cls_scores.shape[1])].astype(float)
    cand = np.isfinite(score) & (score >= min(det.fuse_min_score, det.conf_threshold))
    b, s = out[:4, cand].astype(float), score[cand]
    if not np.any(s >= det.conf_threshold):
        return [np.nan] * len(FEATURES)
    xyxy = np.stack([b[0] - b[2] / 2, b[1] - b[3] / 2, b[0] + b[2] / 2, b[1] + b[3] / 2], axis=1)
    i = int(np.argmax(s))
    sel = _iou_one(xyxy[i], xyxy) > det.fuse_iou
    w, c = s[sel], b[:2, sel]
    mean = (c * w).sum(axis=1) / w.sum()
    sd = np.sqrt(((c - mean[:, None]) ** 2 * w).sum(axis=1) / w.sum())
    rest = s[~sel]
    return [s[i], sel.sum(), sd[0], sd[1], b[2, sel].mean(), b[3, sel].mean(), w.sum(),
            rest.max() if rest.size else 0.0, mean[0] % 8]


def _centre(res) -> np.ndarray:
    d = res.detections
    i = d.best()
    return np.full(2, np.nan) if i is None else np.asarray(d.centers_px[i], float)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=20, help="frames per background and regime (Table 1: 20)")
    a = ap.parse_args()
    yolo, rt = load_detector("yolo"), load_detector("rtdetr")
    F, Y, R, T = [], [], [], []
    for bg in BACKGROUNDS:
        for reg in default_regimes():
            if reg in ("clean", "occluded"):
                continue
            name = _condition_name(bg, reg)
            seed = condition_seed(EVAL_SEED, name)
            frames, truth = render_condition(bg, reg, n_frames=a.frames, scale=yolo.render_scale, seed=seed)
            raw = yolo.raw_outputs(frames)
            for k, f in enumerate(frames):
                F.append(dense_features(yolo, raw[k]))
                Y.append(_centre(yolo.detect(f)))
                R.append(_centre(rt.detect(f)))
            T.append(truth)
    F, Y, R, T = np.array(F), np.array(Y), np.array(R), np.concatenate(T)
    e2 = np.sum((Y - T) ** 2, axis=1)
    ok = np.isfinite(e2)
    print(f"{len(T)} degraded frames; YOLOv10 RMSE {np.sqrt(np.mean(e2[ok])):.4f} px, "
          f"RT-DETR {np.sqrt(np.nanmean(np.sum((R - T) ** 2, axis=1))):.4f} px")
    print("Spearman correlation with YOLOv10's squared error (frames with an estimate):")
    for j, n in enumerate(FEATURES):
        print(f"  {n}: {spearmanr(F[ok, j], e2[ok]).statistic:+.3f}")
    miss = ~ok
    fused = np.where(np.isfinite(R), 0.5 * (Y + R), Y)

    def rmse(esc: np.ndarray) -> float:
        est = np.where(esc[:, None], fused, Y)
        est[miss] = R[miss]
        e = np.sum((est - T) ** 2, axis=1)
        return float(np.sqrt(np.nanmean(e)))

    rng = np.random.default_rng(1)
    for share in (0.1, 0.15, 0.2):
        k = int(share * len(T))
        key = np.where(miss, -np.inf, F[:, 0])
        by_score = np.zeros(len(T), bool)
        by_score[np.argsort(key)[:k]] = True
        rand = np.zeros(len(T), bool)
        rand[rng.choice(len(T), k, replace=False)] = True
        print(f"escalate {share:.0%} and fuse: lowest best score {rmse(by_score):.4f} px, at random "
              f"{rmse(rand):.4f} px")


if __name__ == "__main__":
    main()
