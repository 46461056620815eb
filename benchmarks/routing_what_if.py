#!/usr/bin/env python
"""What-if routing on a finished ``sourceseek evaluate`` run: could an ECA that knows each frame's camera condition
reach RT-DETR's RMSE within the 0.6x budget if (a) the frames it pays RT-DETR for used both detectors, fused, or
(b) YOLOv10 were cheaper? (issue 10's dominance target, session 13).

It reads the run's recorded per-condition results (``OUT/conditions/*.npz``: positions, ms, truth; no detector
runs again) and routes the degraded set's whole conditions with
:func:`sourceseek.perception.evaluate.condition_routing_bound` (greedy on the RMSE within the budget; fitted on the
scored frames, and cross-fitted over 2 folds), for the camera condition (regime) and for background + regime:

- ``--alternative rtdetr``: routed frames get RT-DETR's estimate (the ECA's choice; the rows of Table 1's "What any
  selector could reach");
- ``--alternative fused``: routed frames get the fused estimate and cost the fused run's ms (needs ``fused`` among
  the run's estimators, as in ``sourceseek evaluate``'s default);
- ``--yolo-ms-scale``: YOLOv10's recorded ms (and the routed frames' ms for ``fused``, which runs YOLOv10 too)
  scaled by each factor, RT-DETR's budget unchanged: how much a faster YOLOv10 would buy.

Usage: ``python benchmarks/routing_what_if.py OUT [OUT ...] [--yolo-ms-scale 1,0.8,0.6,0.4,0.2]``; prints a
markdown table per run folder.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from sourceseek.perception.evaluate import condition_routing_bound, position_errors_px
from sourceseek.perception.regimes import is_degraded


def load_degraded(out: Path) -> tuple[dict, np.ndarray, np.ndarray, np.ndarray, int]:
    """(runs, truth, regime keys, background+regime keys, seed) of the degraded conditions of an evaluate run."""
    files = sorted((out / "conditions").glob("*.npz"))
    if not files:
        raise SystemExit(f"{out}: no conditions/*.npz. Fix: pass the --out folder of a finished `sourceseek evaluate`")
    parts, truths, reg, cond, seed = {}, [], [], [], None
    for f in files:
        z = np.load(f, allow_pickle=False)
        cfg = json.loads(str(z["config"]))
        name = cfg["condition"]
        regime = name.split("+", 1)[1] if "+" in name else "clean"
        if not is_degraded(regime):
            continue
        seed = cfg["seed"]
        n = len(z["truth"])
        truths.append(z["truth"])
        reg += [regime] * n
        cond += [name] * n
        for key in z.files:
            if "/" in key and not key.endswith("/threshold"):
                est, field = key.split("/", 1)
                parts.setdefault(est, {}).setdefault(field, []).append(z[key])
    runs = {e: {k: np.concatenate(v) for k, v in fields.items()} for e, fields in parts.items()}
    return runs, np.concatenate(truths), np.asarray(reg), np.asarray(cond), seed


def rmse(runs: dict, truth: np.ndarray, est: str) -> tuple[float, float]:
    e = position_errors_px(runs[est]["pos"], truth)
    hit = np.isfinite(e)
    return (float(np.sqrt(np.mean(e[hit] ** 2))) if hit.any() else float("nan")), float(1 - hit.mean())


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("runs", nargs="+", type=Path, help="--out folders of finished `sourceseek evaluate` runs")
    ap.add_argument("--yolo-ms-scale", default="1,0.8,0.6,0.4,0.2",
                    help="comma-separated factors on YOLOv10's recorded ms (default: 1,0.8,0.6,0.4,0.2)")
    a = ap.parse_args()
    scales = [float(s) for s in a.yolo_ms_scale.split(",")]
    for out in a.runs:
        runs, truth, reg, cond, seed = load_degraded(out)
        print(f"## {out} (seed {seed}, {len(truth)} degraded frames)\n")
        singles = ", ".join(f"{k} {r:.4f} px / {100 * m:.1f} % missed"
                            for k in ("yolo", "rtdetr", "fused") if k in runs for r, m in [rmse(runs, truth, k)])
        print(f"single runs: {singles}; RT-DETR mean {np.mean(runs['rtdetr']['ms_total']):.2f} ms\n")
        print("| routed frames get | YOLOv10 ms x | regime: in-sample | regime: cross-fitted | "
              "background + regime: in-sample | background + regime: cross-fitted |")
        print("|---|---|---|---|---|---|")
        for alt in [k for k in ("rtdetr", "fused") if k in runs]:
            for s in scales:
                r = {k: dict(v) for k, v in runs.items()}
                r["yolo"]["ms_total"] = runs["yolo"]["ms_total"] * s
                if alt == "fused":  # fused runs YOLOv10 too: only its YOLOv10 part gets cheaper
                    r["fused"]["ms_total"] = runs["fused"]["ms_total"] - runs["yolo"]["ms_total"] * (1 - s)
                cells = []
                for keys in (reg, cond):
                    b = condition_routing_bound(r, truth, keys, alternative=alt)
                    cells += [f"{b[v + 'rmse_px']:.4f} ({100 * b[v + 'share_rtdetr']:.0f} %)"
                              for v in ("in_sample_", "cross_fit_")]
                print(f"| {alt} | {s:g} | " + " | ".join(cells) + " |")
        print("\n(RMSE px over the estimates; in brackets the share of frames routed)\n")


if __name__ == "__main__":
    main()
