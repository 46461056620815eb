"""CPU cost of the larger RT-DETRs (issue 10): ms/frame of RT-DETR tiny, r18 and l beside each other, served as
the shipped one is, and what the ECA's cost budget leaves for them.

    python benchmarks/bench_rtdetr_sizes.py [--archs tiny,r18,l] [--frames 100] [--rounds 5] [--threads 1]
        [--json out.json] [--keep DIR]

Each architecture (``configs/rtdetr-{tiny,r18,l}.yaml``, ``sourceseek train rtdetr --arch ...``) is built
**untrained** and exported exactly as a trained one is (:func:`sourceseek.perception.training.export_onnx`: the
ultralytics exporter, dynamic batch, onnxslim, the letterboxed 128 x 160 input of the 120 x 200 camera image,
the sourceseek metadata), then served through :class:`~sourceseek.perception.detectors.OnnxDetector` as the
closed loop does: onnxruntime on the CPU, ``--threads`` intra-op threads (default 1), batch 1, our numpy pre- and
post-processing. Beside them, in the same process, the shipped **trained** ``rtdetr.onnx`` (RT-DETR-tiny) and
``yolo.onnx`` (YOLOv10n).

An untrained network costs what a trained one costs, **once its initial values are broken up**: the RT-DETR
decoder keeps a fixed number of queries whatever the scores (no data-dependent early exit, no NMS), but ultralytics
initialises some tensors to exactly zero (the deformable attention's sampling offsets and attention weights, the
box head's last layer, BN-fused biases) and clones others (the decoder layers are deep copies of one), and the
exporter's simplifier (onnxslim) folds a MatMul by zeros and an Add of zeros away and merges identical MatMuls on
the same input: a freshly built RT-DETR-tiny exports with 27 fewer nodes (25 Add, 2 MatMul) than the trained one
and ran 3.5 % faster (measured; benchmarks/RESULTS.md). ``--raw-init`` keeps that graph; by default every floating
parameter and buffer gets N(0, 1e-3) noise before the export (:func:`like_trained`: still untrained), and the
benchmark reports each graph's operator counts and whether the untrained tiny's equal those of the trained
checkpoint exported the same way.
The benchmark checks that claim by timing, against the untrained tiny export, the shipped trained checkpoint
``rtdetr.pt`` exported today by the same exporter (``rtdetr-tiny-trained``: only the weights differ) and the
shipped ``rtdetr.onnx`` itself (``rtdetr-tiny-shipped``: exported 2026-12-20, with its phase correction in the
post-processing): ratio ``trained / untrained``, expected 1.00 within the noise of the shared machine.

Timing: clean grassland frames (``sample_positions``, seed 20261221), a warm-up of 10 frames per model, then
``--rounds`` rounds over the frames, interleaved frame by frame (every model runs on each frame before the next
frame, the model order rotated from frame to frame), so that a change in the machine's load falls on all models
alike. Per frame: wall ms
(``perf_counter``) end to end (``detect``: pre + onnxruntime + post) and onnxruntime's own ``infer`` ms; per model
and round: CPU seconds of the process (``process_time``), which other jobs on the other core do not inflate, and
its ratio to the untrained tiny's in the same round (median and range over the rounds: paired, so a slow round
falls out).
Reported: params (ONNX graph initialisers), GFLOPs (ultralytics ``get_flops`` at the 128 x 160 input), mean and p95
ms per frame, CPU ms per frame, and each model's ratio to the untrained tiny's in the same run; and YOLOv10's ms
as a share of each RT-DETR's (the hybrid's target is <= 0.6x RT-DETR's ms: a YOLOv10 share s leaves the ECA and
the frames it routes to RT-DETR 0.6 - s of RT-DETR's time).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ARCHS = ("tiny", "r18", "l")
IMAGE_HW, RENDER_SCALE = (120, 200), 2
SEED = 20261221


def _loadavg() -> str:
    try:
        return " ".join(f"{x:.2f}" for x in os.getloadavg())
    except OSError:
        return "n/a"


def like_trained(model, seed: int = 0) -> int:
    """Add N(0, 1e-3) noise to every floating parameter and buffer (BN variances kept positive), so that no tensor
    is all zero and no two are identical and the exporter keeps the operators a trained network has (see the module
    doc). Returns the number of all-zero tensors it found."""
    import torch

    g = torch.Generator().manual_seed(seed)
    zeros = 0
    with torch.no_grad():
        for name, t in list(model.named_parameters()) + list(model.named_buffers()):
            if not t.is_floating_point() or not t.numel():
                continue
            zeros += int(not t.any())
            t.add_(1e-3 * torch.randn(t.shape, generator=g, dtype=t.dtype))
            if name.endswith("running_var"):
                t.abs_()
    return zeros


def op_counts(onnx_path: Path) -> dict:
    import onnx

    counts: dict = {}
    for node in onnx.load(str(onnx_path), load_external_data=False).graph.node:
        counts[node.op_type] = counts.get(node.op_type, 0) + 1
    return dict(sorted(counts.items()))


def export_untrained(arch: str, folder: Path, *, config_dir: Path, raw_init: bool = False) -> tuple[Path, dict]:
    """Build ``arch`` from its config with random weights, save it as an ultralytics checkpoint and export it with
    the training's own exporter; returns the ONNX path and the build figures."""
    from sourceseek.perception.train_options import RECIPES, rtdetr_config
    from sourceseek.perception.training import CONFIGS_DIR, _gflops, configure_ultralytics, export_onnx

    configure_ultralytics(config_dir)
    from ultralytics import RTDETR

    t0 = time.perf_counter()
    model = RTDETR(str(CONFIGS_DIR / rtdetr_config(arch)))
    torch_params = int(sum(p.numel() for p in model.model.parameters()))
    gflops = _gflops(model, (128, 160))
    zero_filled = 0 if raw_init else like_trained(model.model)
    ckpt = folder / f"rtdetr-{arch}-untrained.pt"
    model.save(str(ckpt))
    onnx_path = export_onnx("rtdetr", ckpt, folder / f"rtdetr-{arch}-untrained.onnx", image_hw=IMAGE_HW,
                            render_scale=RENDER_SCALE, imgsz=RECIPES["rtdetr"].imgsz,
                            train_info={"kind": "rtdetr", "arch": arch, "untrained": True}, config_dir=config_dir)
    return onnx_path, {"torch_params": torch_params, "gflops_torch": gflops, "zero_tensors_at_init": zero_filled,
                       "export_s": round(time.perf_counter() - t0, 1),
                       "onnx_mb": round(onnx_path.stat().st_size / 2**20, 1)}


def export_trained_tiny(folder: Path, *, config_dir: Path) -> Path | None:
    """The shipped trained RT-DETR-tiny checkpoint (``models/rtdetr.pt``) exported by today's exporter."""
    from sourceseek.perception.detectors import MODELS_DIR
    from sourceseek.perception.train_options import RECIPES
    from sourceseek.perception.training import export_onnx

    ckpt = MODELS_DIR / "rtdetr.pt"
    if not ckpt.is_file():
        return None
    return export_onnx("rtdetr", ckpt, folder / "rtdetr-tiny-trained.onnx", image_hw=IMAGE_HW,
                       render_scale=RENDER_SCALE, imgsz=RECIPES["rtdetr"].imgsz, config_dir=config_dir)


def time_models(models: dict, frames: np.ndarray, *, rounds: int) -> dict:
    """Interleaved rounds over ``models`` (name -> OnnxDetector); per-frame wall and infer ms, CPU s per round."""
    names = list(models)
    wall = {n: [] for n in names}
    infer = {n: [] for n in names}
    cpu = {n: [] for n in names}
    for det in models.values():
        for img in frames[:10]:
            det.detect(img)
    for r in range(rounds):
        spent = {n: 0.0 for n in names}
        for k, img in enumerate(frames):  # every model on each frame, in an order rotated from frame to frame
            j = (r * len(frames) + k) % len(names)
            for n in names[j:] + names[:j]:
                c0 = time.process_time()
                t0 = time.perf_counter()
                res = models[n].detect(img)
                wall[n].append((time.perf_counter() - t0) * 1e3)
                spent[n] += time.process_time() - c0
                infer[n].append(res.timings_ms["infer"])
        for n in names:
            cpu[n].append(spent[n] * 1e3 / len(frames))
    out = {}
    for n in names:
        w, i = np.asarray(wall[n]), np.asarray(infer[n])
        out[n] = {"mean_ms": float(w.mean()), "p95_ms": float(np.percentile(w, 95)), "median_ms": float(np.median(w)),
                  "infer_mean_ms": float(i.mean()), "infer_p95_ms": float(np.percentile(i, 95)),
                  "cpu_ms": float(np.mean(cpu[n])), "cpu_ms_per_round": [round(x, 3) for x in cpu[n]],
                  "frames_timed": int(w.size)}
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--archs", default=",".join(ARCHS), help="RT-DETR architectures to build (tiny, r18, l)")
    ap.add_argument("--frames", type=int, default=100, help="frames per model per round")
    ap.add_argument("--rounds", type=int, default=5, help="interleaved rounds")
    ap.add_argument("--threads", type=int, default=1, help="onnxruntime intra-op threads (and torch's for the export)")
    ap.add_argument("--json", type=Path, default=None, help="write the results here")
    ap.add_argument("--keep", type=Path, default=None, help="keep the untrained exports in this folder")
    ap.add_argument("--raw-init", action="store_true", help="export the zero-initialised tensors as built (the "
                    "simplifier then drops operators a trained network keeps)")
    a = ap.parse_args(argv)
    archs = [s.strip() for s in a.archs.split(",") if s.strip()]
    from sourceseek.perception.train_options import RTDETR_ARCHS

    bad = [x for x in archs if x not in RTDETR_ARCHS]
    if bad or "tiny" not in archs:
        ap.error(f"--archs: {bad or 'tiny missing'}; give a list of {', '.join(RTDETR_ARCHS)} that includes tiny "
                 "(the baseline)")
    import torch

    torch.set_num_threads(a.threads)
    from sourceseek.perception.detectors import MODELS_DIR, OnnxDetector
    from sourceseek.world import Camera, paper_scenario, sample_positions

    sc = paper_scenario()
    cam = Camera(sc, background="grassland", scale=RENDER_SCALE)
    truth, _ = sample_positions(sc, a.frames, seed=SEED)
    frames = np.stack([cam.render(p) for p in truth])
    results = {"machine": f"{platform.machine()}, {os.cpu_count()} cores, {platform.system()}",
               "date_utc": time.strftime("%Y-%m-%d %H:%M", time.gmtime()), "load_start": _loadavg(),
               "threads": a.threads, "frames": a.frames, "rounds": a.rounds, "input_hw": [128, 160], "models": {}}
    with tempfile.TemporaryDirectory(prefix="bench-rtdetr-sizes-") as tmp:
        folder = a.keep or Path(tmp)
        folder.mkdir(parents=True, exist_ok=True)
        paths, built = {}, {}
        for arch in archs:
            print(f"building and exporting RT-DETR {arch} (untrained) ...", flush=True)
            paths[f"rtdetr-{arch}"], built[f"rtdetr-{arch}"] = export_untrained(arch, folder,
                                                                               config_dir=Path(tmp) / "ultralytics",
                                                                               raw_init=a.raw_init)
        trained = export_trained_tiny(folder, config_dir=Path(tmp) / "ultralytics")
        if trained is not None:
            paths["rtdetr-tiny-trained"] = trained
        paths["rtdetr-tiny-shipped"] = MODELS_DIR / "rtdetr.onnx"
        paths["yolo-shipped"] = MODELS_DIR / "yolo.onnx"
        models = {n: OnnxDetector(p, threads=a.threads) for n, p in paths.items()}
        results["load_before_timing"] = _loadavg()
        print(f"timing {len(models)} models x {a.frames} frames x {a.rounds} rounds ...", flush=True)
        timed = time_models(models, frames, rounds=a.rounds)
        ops = {n: op_counts(p) for n, p in paths.items()}
    results["load_end"] = _loadavg()
    results["raw_init"] = bool(a.raw_init)
    if "rtdetr-tiny-trained" in ops:
        results["untrained_tiny_graph_equals_trained"] = ops["rtdetr-tiny"] == ops["rtdetr-tiny-trained"]
    base = timed["rtdetr-tiny"]
    for n, det in models.items():
        m = {"params": int(det.metadata.get("params", 0)), "gflops": float(det.metadata.get("gflops") or "nan"),
             "input_hw": list(det.network_input_hw), "nodes": sum(ops[n].values()), "ops": ops[n],
             **built.get(n, {}), **timed[n]}
        m["ratio_to_tiny"] = m["mean_ms"] / base["mean_ms"]
        m["cpu_ratio_to_tiny"] = m["cpu_ms"] / base["cpu_ms"]
        paired = np.asarray(m["cpu_ms_per_round"]) / np.asarray(base["cpu_ms_per_round"])
        m["cpu_ratio_to_tiny_by_round"] = {"median": float(np.median(paired)), "min": float(paired.min()),
                                           "max": float(paired.max())}
        results["models"][n] = m
    untrained = timed["rtdetr-tiny"]
    results["trained_over_untrained_tiny"] = {
        n: {"mean_ms": timed[n]["mean_ms"] / untrained["mean_ms"], "cpu_ms": timed[n]["cpu_ms"] / untrained["cpu_ms"],
            "infer_mean_ms": timed[n]["infer_mean_ms"] / untrained["infer_mean_ms"],
            "cpu_by_round": results["models"][n]["cpu_ratio_to_tiny_by_round"]}
        for n in ("rtdetr-tiny-trained", "rtdetr-tiny-shipped") if n in timed}
    yolo = timed["yolo-shipped"]
    results["yolo_share"] = {n: {"mean_ms": yolo["mean_ms"] / timed[n]["mean_ms"], "cpu_ms": yolo["cpu_ms"] /
                                 timed[n]["cpu_ms"]} for n in timed if n.startswith("rtdetr")}
    print(f"\n{results['machine']}, {results['date_utc']} UTC, {a.threads} onnxruntime thread(s), batch 1, "
          f"{a.frames} frames x {a.rounds} rounds, load {results['load_start']} -> {results['load_end']}")
    print("| model | params | GFLOPs | ms/frame mean | p95 | infer ms | CPU ms/frame | to tiny (wall / CPU) | "
          "to tiny, CPU, by round: median (range) | YOLOv10 share (wall / CPU) |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    for n, m in results["models"].items():
        ys = results["yolo_share"].get(n)
        share = f"{ys['mean_ms']:.2f} / {ys['cpu_ms']:.2f}" if ys else "-"
        pr = m["cpu_ratio_to_tiny_by_round"]
        print(f"| {n} | {m['params'] / 1e6:.2f} M | {m['gflops']:.2f} | {m['mean_ms']:.2f} | {m['p95_ms']:.2f} | "
              f"{m['infer_mean_ms']:.2f} | {m['cpu_ms']:.2f} | {m['ratio_to_tiny']:.2f} / {m['cpu_ratio_to_tiny']:.2f} | "
              f"{pr['median']:.2f} ({pr['min']:.2f}-{pr['max']:.2f}) | {share} |")
    print(f"untrained tiny's graph (operator counts) equals the trained checkpoint's: "
          f"{results.get('untrained_tiny_graph_equals_trained')} (nodes: "
          + ", ".join(f"{n} {m['nodes']}" for n, m in results["models"].items()) + ")")
    for n, t in results["trained_over_untrained_tiny"].items():
        print(f"{n} / untrained tiny: wall {t['mean_ms']:.3f}, CPU {t['cpu_ms']:.3f}, infer {t['infer_mean_ms']:.3f}, "
              f"CPU by round median {t['cpu_by_round']['median']:.3f} ({t['cpu_by_round']['min']:.3f}-"
              f"{t['cpu_by_round']['max']:.3f})")
    if a.json:
        a.json.write_text(json.dumps(results, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
