#!/usr/bin/env python
"""Fit the fused estimator's weights (``perception.FUSED_WEIGHTS_RTDETR``) and check its agreement gate.

Renders degraded frames that no benchmark uses (every regime of ``sourceseek.perception.regimes.default_regimes``
but clean: each degradation at levels 1 and 2, the presets and occlusion; ``--frames`` per condition on the paper's
four backgrounds; the condition's seed derived from ``--seed`` as ``sourceseek evaluate`` derives it from its own),
runs the shipped YOLOv10 and RT-DETR on each (batch 1, through ``load_estimator``), and prints:

- RT-DETR's minimum-variance weight per axis (``perception.fusion_weights``) on the frames where both found the
  robot, with both detectors' error spread and correlation per axis;
- how far apart the two estimates were (the agreement gate ``FUSED_AGREE_PX`` fuses within it);
- the RMSE (map px, over frames with an estimate), miss rate and gross rate (> 2 px) of YOLOv10, RT-DETR and the
  fused rule at the fitted weights, on these fitting frames.

Usage: ``python benchmarks/fit_fusion.py [--frames 60] [--seed 555]`` (~2 min on one core at 60 frames).
"""

from __future__ import annotations

import argparse
import os

os.environ.setdefault("OMP_NUM_THREADS", "1")

import numpy as np  # noqa: E402

from sourceseek.perception import fusion_weights, load_estimator  # noqa: E402
from sourceseek.perception.evaluate import _condition_name, condition_seed, render_condition  # noqa: E402
from sourceseek.perception.regimes import default_regimes  # noqa: E402

BACKGROUNDS = ("grassland", "cracked_land", "ocean1", "ocean2")


def _stats(pos: np.ndarray, truth: np.ndarray) -> str:
    e = np.hypot(*(pos - truth).T)
    ok = np.isfinite(e)
    return (f"RMSE {np.sqrt(np.mean(e[ok] ** 2)):.4f} px, miss {100 * (1 - ok.mean()):.1f} %, "
            f"> 2 px {100 * np.mean(e[ok] > 2):.2f} %")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=60, help="frames per background and regime")
    ap.add_argument("--seed", type=int, default=555, help="base seed (not the test sets' seeds)")
    a = ap.parse_args()
    y, r = load_estimator("yolo"), load_estimator("rtdetr")
    P = {"yolo": [], "rtdetr": []}
    T = []
    for bg in BACKGROUNDS:
        for reg in default_regimes():
            if reg == "clean":
                continue
            name = _condition_name(bg, reg)
            seed = condition_seed(a.seed, name)
            frames, truth = render_condition(bg, reg, n_frames=a.frames, scale=y.render_scale, seed=seed)
            for k, est in (("yolo", y), ("rtdetr", r)):
                for f in frames:
                    p = est.estimate(f).position_px
                    P[k].append(np.full(2, np.nan) if p is None else p)
            T.append(truth)
    T = np.concatenate(T)
    py, pr = np.array(P["yolo"]), np.array(P["rtdetr"])
    ey, er = py - T, pr - T
    both = np.isfinite(ey).all(1) & np.isfinite(er).all(1)
    print(f"{len(T)} frames, {int(both.sum())} with both estimates")
    for ax, n in ((0, "x"), (1, "y")):
        c = np.cov(ey[both, ax], er[both, ax])
        print(f"  {n}: sd YOLOv10 {np.sqrt(c[0, 0]):.4f}, RT-DETR {np.sqrt(c[1, 1]):.4f}, "
              f"correlation {c[0, 1] / np.sqrt(c[0, 0] * c[1, 1]):.3f}")
    w = fusion_weights(ey, er)
    print(f"RT-DETR weight (x, y): ({w[0]:.3f}, {w[1]:.3f})")
    gap = np.hypot(*(py - pr)[both].T)
    print(f"distance between the two estimates: median {np.median(gap):.3f}, p99 {np.percentile(gap, 99):.3f}, "
          f"max {gap.max():.3f} px; > 1 px on {int((gap > 1).sum())} frames")
    fused = np.where(np.isfinite(py), py, pr)
    fused[both] = (1 - np.asarray(w)) * py[both] + np.asarray(w) * pr[both]
    for k, p in (("YOLOv10", py), ("RT-DETR", pr), ("fused", fused)):
        print(f"  {k}: {_stats(p, T)}")


if __name__ == "__main__":
    main()
