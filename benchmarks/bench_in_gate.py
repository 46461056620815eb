#!/usr/bin/env python
"""What the loop's in-gate score costs per frame (``LoopConfig.gate_score``; issue 10, session 9).

For each detector, on harsh frames (where most frames need it) and clean ones: the CPU time of ``detect()`` alone
against ``detect()`` followed by ``OnnxDetector.candidates`` at half the calibrated threshold (the decode again of
the kept output: no second inference) and ``Detections.best_near``, interleaved in turns in the same process, so the
ratio is robust to the machine's load. Also the share of frames whose weaker boxes include one within 4 px of the
truth (what the in-gate path can add).

Usage: ``python benchmarks/bench_in_gate.py [--frames 100] [--rounds 5]``
"""

from __future__ import annotations

import argparse
import os
import platform
import time

os.environ.setdefault("OMP_NUM_THREADS", "1")

import numpy as np  # noqa: E402


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--frames", type=int, default=100)
    ap.add_argument("--rounds", type=int, default=5)
    ap.add_argument("--fraction", type=float, default=0.5)
    ap.add_argument("--background", default="grassland")
    a = ap.parse_args(argv)
    from sourceseek.perception.detectors import load_detector
    from sourceseek.perception.evaluate import render_condition

    print(f"machine: {platform.machine()}, {os.cpu_count()} cores; {time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}; "
          f"load {os.getloadavg()[0]:.1f}; {a.frames} frames per regime on {a.background}")
    for regime in ("harsh", "clean"):
        frames, truth = render_condition(a.background, regime, n_frames=a.frames, scale=2, seed=4711)
        for kind in ("yolo", "rtdetr"):
            det = load_detector(kind)
            s = a.fraction * det.conf_threshold
            base = with_gate = 0.0
            near = 0
            for r in range(a.rounds):
                t0 = time.process_time()
                for im in frames:
                    det.detect(im)
                base += time.process_time() - t0
                t0 = time.process_time()
                for im, p in zip(frames, truth):
                    det.detect(im)
                    i = det.candidates(s).best_near(p, 4.0, s)
                    near += (i is not None) and r == 0
                with_gate += time.process_time() - t0
            n = a.rounds * len(frames)
            print(f"{regime:6s} {kind:7s} detect {base / n * 1e3:.3f} ms CPU, + in-gate decode "
                  f"{(with_gate - base) / n * 1e3:.3f} ms ({with_gate / base:.3f}x); a box >= {s:.3f} within 4 px of "
                  f"the truth on {near / len(frames):.0%} of the frames")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
