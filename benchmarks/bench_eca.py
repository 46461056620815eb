"""Benchmark the ECA's graph: ms per frame of the shipped ECA against the stride-1 graph shipped before
2026-12-20 evening (4 conv stages on the frame at map resolution, complexity measures at camera resolution),
in the same process, interleaved, CPU time.

    python benchmarks/bench_eca.py [--rounds 7] [--threads 1] [--batches 1,4,32] [--baseline FILE]

The baseline is that architecture (``EcaArch()``: stride 1, pool 2, widths 8/16/32/32) exported here with
random weights (the time of a graph does not depend on its weights; needs torch, the ``[train]`` extra), or an
ECA file given with ``--baseline``. The candidates are the shipped file and the default training architecture
(``default_eca_arch``) exported the same way, so the shipped file's time can be told from its architecture's.
Frames: rendered camera frames of the paper's backgrounds, half through the ``mild`` camera model. Each round
times every graph for at least 0.3 s of CPU per batch size, in turn; the table gives the median and the best
round, and the ratio of medians to the baseline's.
"""

from __future__ import annotations

import argparse
import io
import os
import platform
import sys
import time

import numpy as np


def _session(model_bytes_or_path, threads: int):
    import onnxruntime as ort

    from sourceseek.perception.detectors import cpu_session_options

    return ort.InferenceSession(model_bytes_or_path, sess_options=cpu_session_options(threads),
                                providers=["CPUExecutionProvider"])


def _export(arch) -> bytes:
    import torch

    from sourceseek.perception.eca import build_torch_eca

    class Soft(torch.nn.Module):
        def __init__(self):
            super().__init__()
            self.m = build_torch_eca(arch)

        def forward(self, x):
            return torch.softmax(self.m(x), dim=1)

    buf = io.BytesIO()
    torch.onnx.export(Soft().eval(), (torch.zeros((1, *arch.frame_hw, 3), dtype=torch.uint8),), buf,
                      input_names=["frames"], output_names=["probs"],
                      dynamic_axes={"frames": {0: "batch"}, "probs": {0: "batch"}}, opset_version=17, dynamo=False)
    return buf.getvalue()


def _frames(n: int) -> np.ndarray:
    from sourceseek.config import PAPER_BACKGROUNDS
    from sourceseek.perception.evaluate import render_condition

    out = []
    for i, bg in enumerate(PAPER_BACKGROUNDS):
        for regime in ("clean", "mild"):
            out.append(render_condition(bg, regime, n_frames=max(1, n // 8), scale=2, seed=900 + i)[0])
    return np.concatenate(out)


def _time(sess, frames: np.ndarray, batch: int, min_cpu_s: float = 0.3) -> float:
    name = sess.get_inputs()[0].name
    x = np.ascontiguousarray(frames[:batch])
    sess.run(None, {name: x})
    t0, n = time.process_time(), 0
    while time.process_time() - t0 < min_cpu_s:
        sess.run(None, {name: x})
        n += batch
    return (time.process_time() - t0) / n * 1e3


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--rounds", type=int, default=7)
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--batches", default="1,4,32")
    ap.add_argument("--baseline", default=None, help="an ECA .onnx file to use as the baseline")
    a = ap.parse_args(argv)
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    from sourceseek.perception.eca import EcaArch, default_eca_arch, default_eca_path

    frames = _frames(64)
    batches = [int(b) for b in a.batches.split(",")]
    graphs = {"before: stride 1, 4 stages at map resolution (EcaArch())":
              _session(a.baseline or _export(EcaArch()), a.threads),
              "default_eca_arch (stride 4, 3 stages at 30 x 50)": _session(_export(default_eca_arch((120, 200), 2)),
                                                                           a.threads),
              f"shipped {default_eca_path().name}": _session(str(default_eca_path()), a.threads)}
    res = {(g, b): [] for g in graphs for b in batches}
    load0 = os.getloadavg()
    for _ in range(a.rounds):
        for b in batches:
            for g, s in graphs.items():
                res[(g, b)].append(_time(s, frames, b))
    load1 = os.getloadavg()
    print(f"{time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}, {platform.machine()} {os.cpu_count()} cores, "
          f"Python {sys.version.split()[0]}, onnxruntime threads {a.threads}; load average before "
          f"{'/'.join(f'{v:.1f}' for v in load0)}, after {'/'.join(f'{v:.1f}' for v in load1)}; {a.rounds} rounds")
    print()
    print("| graph | batch | ms per frame, median of rounds (CPU) | best round | x the baseline's median |")
    print("|---|---|---|---|---|")
    base = next(iter(graphs))
    for b in batches:
        for g in graphs:
            med = float(np.median(res[(g, b)]))
            print(f"| {g} | {b} | {med:.3f} | {min(res[(g, b)]):.3f} | "
                  f"{med / float(np.median(res[(base, b)])):.2f} |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
