"""Rebuild the shipped detectors (YOLOv10n of 2026-12-15 and RT-DETR-tiny of 2026-12-20) as they were made.

Three phases on the CPU, each one continuing from the previous phase's checkpoint (``--init``); both detectors get
the same data, the same augmentations (``train_options._AUG``) and, in phases 2 and 3, the same optimiser settings:

1. ``data/det``: 2,500 frames with mild random camera noise (``--noise mild``), from scratch
   (YOLOv10n 23 epochs / 0.42 h cap, RT-DETR-tiny 14 epochs / 0.6 h; the shipped RT-DETR's phase 1 was trained
   at 128 x 128 stretched, today's recipe letterboxes it as in phases 2 and 3);
2. ``data/det_mix``: 3,000 frames, a seeded camera model per frame (``--degrade-mix random``: 25 % clean, one
   effect or all of them at a level up to harsh), letterboxed for both (caps 0.5 h / 0.95 h: 18 / 14 epochs here);
3. (tried, **not shipped**) ``data/det_mix_neg``: the same 3,000 frames plus 600 robot-free hard negatives
   (``--negatives 600``; caps 0.3 h / 0.5 h: 11 / 7 epochs here). It lowered YOLOv10's calibrated threshold
   (0.641 -> 0.423) and its misses, but the lower threshold lets false boxes through on harsh frames (degraded
   mixed set: RMSE 1.19 px, 0.1 % gross errors, against 0.145 px and none), and RT-DETR's threshold stayed at
   0.87. Not shipped; phase 4 continues from phase 2.
4. ``data/det_mix`` again (the same 3,000 frames as phase 2), **RT-DETR only**, continuing from phase 2's
   checkpoint with the same optimiser settings for a wall-time cap of 1.1 h (17 epochs here, 2026-12-20, one
   torch thread, the other core shared): the longer training the issue asks of the transformer. YOLOv10 stays at
   phase 2. The shipped models are YOLOv10 of phase 2 and RT-DETR of phase 4: ``--phase 1 --phase 2 --phase 4``.

    python scripts/train_detectors.py --root data --runs runs [--phase 1|2|3] [--ship]

Every phase resumes when rerun (ultralytics' last.pt); the epochs a wall-time cap buys depend on the machine
(measured: 2-core x86-64 CPU shared with other jobs, one torch thread per detector, both detectors at once).
Needs ``pip install sourceseek[train]``. Afterwards: ``sourceseek calibrate`` (score thresholds), then
``sourceseek train eca`` (its labels use these detectors).
"""

from __future__ import annotations

import argparse
import subprocess
import sys
from pathlib import Path

BACKGROUNDS = "coral_sea,cracked_land,desert,flagstone,grass_gray,grassland,gravel,meadow,ocean1,ocean2"
DATASETS = {
    1: ("det", ["--n", "2500", "--seed", "0", "--noise", "mild"]),
    2: ("det_mix", ["--n", "3000", "--seed", "1", "--degrade-mix", "random"]),
    3: ("det_mix_neg", ["--n", "3000", "--seed", "1", "--degrade-mix", "random", "--negatives", "600"]),
    4: ("det_mix", ["--n", "3000", "--seed", "1", "--degrade-mix", "random"]),
}
HOURS = {1: {"yolo": 0.42, "rtdetr": 0.6}, 2: {"yolo": 0.5, "rtdetr": 0.95}, 3: {"yolo": 0.3, "rtdetr": 0.5},
         4: {"rtdetr": 1.1}}
INIT_PHASE = {2: 1, 3: 2, 4: 2}  # the phase whose checkpoint each phase continues from
FINE_TUNE = {"warmup_epochs": 0.0, "optimizer": "AdamW", "lr0": 0.0005}  # phases 2 and 3, both detectors


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--root", type=Path, default=Path("data"), help="datasets folder")
    ap.add_argument("--runs", type=Path, default=Path("runs"), help="training runs folder")
    ap.add_argument("--phase", type=int, choices=(1, 2, 3, 4), action="append",
                    help="phases to run (default 1, 2 and 4: the shipped models)")
    ap.add_argument("--ship", action="store_true", help="copy the last phase's models into the package")
    a = ap.parse_args(argv)
    import sourceseek.perception.training  # noqa: F401  (fails early without the [train] extra)

    phases = sorted(a.phase or (1, 2, 4))
    for ph in phases:
        name, opts = DATASETS[ph]
        data = a.root / name
        subprocess.run([sys.executable, "-m", "sourceseek.cli", "dataset", "--out", str(data), *opts, "-b", BACKGROUNDS,
                        "--no-progress"], check=True)
        procs = []
        for kind in HOURS[ph]:  # one process per detector, one torch thread each, side by side
            init = None if ph == 1 else a.runs / f"phase{INIT_PHASE[ph]}" / kind / kind / "weights" / "best.pt"
            code = (f"from sourceseek.perception.training import train_detector; "
                    f"train_detector({kind!r}, data={str(data)!r}, out={str(a.runs / f'phase{ph}' / kind)!r}, "
                    f"epochs=60 if {ph} > 1 else None, time_hours={HOURS[ph][kind]}, threads=1, seed=0, "
                    f"init_weights={None if init is None else str(init)!r}, "
                    f"hyper={FINE_TUNE if ph > 1 else None!r}, "
                    f"ship={a.ship and ph == max(p for p in phases if kind in HOURS[p])})")
            procs.append(subprocess.Popen([sys.executable, "-c", code]))
        if any(p.wait() for p in procs):
            print(f"phase {ph}: a training failed; rerun to resume", file=sys.stderr)
            return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
