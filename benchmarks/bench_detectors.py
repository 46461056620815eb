"""Benchmark the shipped detectors: ms/frame (batch 1, end to end), RMSE through the same path,
batch throughput, and the ratio against eager ultralytics inference in the same process.

    python benchmarks/bench_detectors.py [--frames 300] [--batch 16] [--threads 1]
        [--background grassland] [--json out.json] [--no-eager]
        [--model NAME=PATH ...] [--regimes blur@1,lowlight@2,...] [--regime-backgrounds a,b]

``--model NAME=PATH`` benchmarks another ONNX detector file beside the shipped ones in the same
process (e.g. a retrained model against the shipped one). ``--regimes`` also measures accuracy
(RMSE, misses, > 2 px) on degraded frames (sourceseek.perception.regimes) of ``--regime-backgrounds``.

End to end = ``OnnxDetector.detect(image)``: resize/normalise, onnxruntime, decode, map back
to map pixels (what the closed loop calls). RMSE is the Euclidean error (px) of the
highest-confidence box centre against the true position, over frames with a detection.
The eager baseline is ``ultralytics`` ``model.predict`` on the training checkpoint
(``models/<kind>.pt``) with torch at the same thread count: its own pre/post-processing, fed the
same canvas (grey rows added to the camera image when our letterbox adds them) and shifted by the
model's calibrated ``center_correction_px``, so the two paths are comparable box for box.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import time

import numpy as np


def _stats(ms: list[float]) -> dict:
    a = np.asarray(ms)
    return {"mean_ms": float(a.mean()), "p95_ms": float(np.percentile(a, 95)), "median_ms": float(np.median(a))}


def _rmse(est: list, truth: np.ndarray) -> dict:
    err = [float(np.hypot(*(e - t))) for e, t in zip(est, truth) if e is not None]
    missed = sum(e is None for e in est)
    e = np.asarray(err) if err else np.asarray([np.nan])
    return {"rmse_px": float(np.sqrt(np.mean(e ** 2))), "median_err_px": float(np.median(e)),
            "max_err_px": float(np.max(e)), "no_detection": int(missed), "frames": len(est)}


def _accuracy(det, frames: np.ndarray, truth: np.ndarray) -> dict:
    est = [det.detect(img).detections.best_center_px() for img in frames]
    err = np.array([np.inf if e is None else float(np.hypot(*(e - t))) for e, t in zip(est, truth)])
    ok = np.isfinite(err)
    return {"rmse_px": float(np.sqrt(np.mean(err[ok] ** 2))) if ok.any() else float("nan"),
            "miss_rate": float(1 - ok.mean()), "gross_rate": float(np.mean(err[ok] > 2.0)) if ok.any() else
            float("nan"), "fail_rate": float(np.mean(~ok | (np.where(ok, err, 0) > 2.0))), "frames": int(len(err))}


def bench_kind(kind: str, frames: np.ndarray, truth: np.ndarray, *, threads: int, batch: int, eager: bool,
               model_path=None, regime_sets=None) -> dict:
    from sourceseek.perception.detectors import MODELS_DIR, load_detector

    det = load_detector(kind, threads=threads, model_path=model_path)
    for img in frames[:10]:  # warm-up
        det.detect(img)
    ms, est, stage = [], [], {"pre": [], "infer": [], "post": []}
    for img in frames:
        t0 = time.perf_counter()
        r = det.detect(img)
        ms.append((time.perf_counter() - t0) * 1e3)
        est.append(r.detections.best_center_px())
        for k in stage:
            stage[k].append(r.timings_ms[k])
    out = {"kind": kind, "onnx": {**_stats(ms), **_rmse(est, truth),
                                  "stages_mean_ms": {k: float(np.mean(v)) for k, v in stage.items()}},
           "network_input_hw": list(det.network_input_hw), "params": int(det.metadata.get("params", 0)),
           "gflops": det.metadata.get("gflops"), "model_path": str(det.model_path)}
    if regime_sets:
        out["regimes"] = {name: _accuracy(det, f, t) for name, (f, t) in regime_sets.items()}
    if det.phase_correction is not None:  # the same network without its sub-pixel phase correction
        pc, det.phase_correction = det.phase_correction, None
        out["onnx_no_phase_correction"] = _rmse([det.detect(img).detections.best_center_px() for img in frames], truth)
        if regime_sets:
            out["regimes_no_phase_correction"] = {name: _accuracy(det, f, t) for name, (f, t) in regime_sets.items()}
        det.phase_correction = pc
    if batch > 0:
        n = (len(frames) // batch) * batch
        det.detect_batch(frames[:batch])
        t0 = time.perf_counter()
        for i in range(0, n, batch):
            det.detect_batch(frames[i:i + batch])
        dt = time.perf_counter() - t0
        t1 = time.perf_counter()
        for img in frames[:n]:
            det.detect(img)
        dt1 = time.perf_counter() - t1
        out["batch"] = {"batch": batch, "frames_per_s": n / dt, "batch1_frames_per_s": n / dt1}
    if eager:
        pt = MODELS_DIR / f"{kind}.pt"
        try:
            import torch
            from ultralytics import RTDETR, YOLO
        except ImportError:
            out["eager"] = "skipped: torch/ultralytics not installed"
            return out
        if not pt.is_file():
            out["eager"] = f"skipped: {pt} missing"
            return out
        torch.set_num_threads(threads)
        model = (YOLO if kind == "yolo" else RTDETR)(str(pt))
        if kind == "yolo":
            model.model.model[-1].end2end = det.metadata.get("head") == "one2one"
        imgsz = int(det.metadata["imgsz"])
        if kind == "rtdetr" and det.geometry.preprocess == "letterbox":
            imgsz = list(det.network_input_hw)  # ultralytics' RT-DETR predictor stretches to imgsz: give it ours
        g = det.geometry  # give ultralytics the same canvas (our letterbox adds grey rows; exact, see tests)
        pad = int(g.pad_top * g.image_hw[0] / g.resized_hw[0]) if g.preprocess == "letterbox" else 0
        bgr = [np.pad(img[..., ::-1], ((pad, pad), (0, 0), (0, 0)), constant_values=114) for img in frames]
        for im in bgr[:5]:
            model.predict(im, imgsz=imgsz, conf=det.conf_threshold, verbose=False, device="cpu")
        ems, eest = [], []
        for im in bgr:
            t0 = time.perf_counter()
            r = model.predict(im, imgsz=imgsz, conf=det.conf_threshold, verbose=False, device="cpu")[0]
            ems.append((time.perf_counter() - t0) * 1e3)
            if len(r.boxes):
                j = int(r.boxes.conf.argmax())
                raw = (r.boxes.xyxy[j].numpy().reshape(2, 2).mean(0) - [0, pad]) / det.render_scale
                eest.append(det.corrected_centers_px(raw)[0])  # the same corrections as the ONNX path
            else:
                eest.append(None)
        out["eager"] = {**_stats(ems), **_rmse(eest, truth)}
        out["speedup_vs_eager"] = out["eager"]["mean_ms"] / out["onnx"]["mean_ms"]
        plain = load_detector(kind, threads=threads, box_fusion=False)  # the network's own best box
        pest = [plain.detect(img).detections.best_center_px() for img in frames]
        out["onnx_no_fusion"] = _rmse(pest, truth)
        d = [float(np.hypot(*(a - b))) for a, b in zip(pest, eest) if a is not None and b is not None]
        out["onnx_vs_eager_max_diff_px"] = max(d) if d else None
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--frames", type=int, default=300)
    ap.add_argument("--batch", type=int, default=16)
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--background", default="grassland")
    ap.add_argument("--seed", type=int, default=31337)
    ap.add_argument("--kinds", default="yolo,rtdetr")
    ap.add_argument("--json", default=None)
    ap.add_argument("--no-eager", action="store_true")
    ap.add_argument("--model", action="append", default=[], help="NAME=PATH: also benchmark this ONNX detector")
    ap.add_argument("--regimes", default="", help="comma-separated regimes for the accuracy table, e.g. blur@1")
    ap.add_argument("--regime-backgrounds", default="grassland,cracked_land,ocean1,ocean2")
    ap.add_argument("--regime-frames", type=int, default=60, help="frames per regime and background")
    ap.add_argument("--write-cards", action="store_true",
                    help="(re)write the model cards perception/models/<kind>.md with these measurements")
    a = ap.parse_args(argv)
    if not a.no_eager:
        os.environ.setdefault("YOLO_OFFLINE", "1")
        from sourceseek.perception.training import configure_ultralytics

        configure_ultralytics()
    from sourceseek.world import Camera, paper_scenario, sample_positions

    sc = paper_scenario()
    cam = Camera(sc, background=a.background, scale=2)
    truth, _ = sample_positions(sc, a.frames, seed=a.seed)
    frames = np.stack([cam.render(p) for p in truth])
    results = {"machine": f"{platform.machine()}, {os.cpu_count()} cores", "date_utc": time.strftime("%Y-%m-%d %H:%M"),
               "background": a.background, "frames": a.frames, "threads": a.threads, "kinds": []}
    regime_sets = {}
    if a.regimes:
        from sourceseek.perception.evaluate import render_condition

        for reg in a.regimes.split(","):
            fs, ts = [], []
            for i, bg in enumerate(a.regime_backgrounds.split(",")):
                f, t = render_condition(bg, reg, n_frames=a.regime_frames, scale=2, seed=a.seed + 101 * i)
                fs.append(f)
                ts.append(t)
            regime_sets[reg] = (np.concatenate(fs), np.concatenate(ts))
        results["regime_backgrounds"] = a.regime_backgrounds
    todo = [(k, k, None) for k in a.kinds.split(",")]
    for item in a.model:
        name, _, path = item.partition("=")
        from sourceseek.perception.detectors import OnnxDetector

        todo.append((name, OnnxDetector(path).kind, path))
    for name, kind, path in todo:
        r = bench_kind(kind, frames, truth, threads=a.threads, batch=a.batch, eager=not a.no_eager and path is None,
                       model_path=path, regime_sets=regime_sets)
        r["name"] = name
        results["kinds"].append(r)
        o = r["onnx"]
        for reg, acc in r.get("regimes", {}).items():
            print(f"{name:12s} {reg:12s} RMSE {acc['rmse_px']:.3f} px  miss {acc['miss_rate']:.3f}  "
                  f">2px {acc['gross_rate']:.3f}  miss-or-gross {acc['fail_rate']:.3f}  ({acc['frames']} frames)")
        kind = name
        line = (f"{kind:7s} onnx  {o['mean_ms']:6.2f} ms mean  {o['p95_ms']:6.2f} ms p95  RMSE {o['rmse_px']:.3f} px  "
                f"(no det {o['no_detection']}/{o['frames']})  stages {', '.join(f'{k} {v:.2f}' for k, v in o['stages_mean_ms'].items())}")
        print(line)
        if "onnx_no_phase_correction" in r:
            print(f"{'':7s} without its phase correction: RMSE {r['onnx_no_phase_correction']['rmse_px']:.3f} px")
            for reg, acc in r.get("regimes_no_phase_correction", {}).items():
                print(f"{name:12s} {reg:12s} RMSE {acc['rmse_px']:.3f} px  miss {acc['miss_rate']:.3f}  "
                      f">2px {acc['gross_rate']:.3f}  (without the phase correction)")
        if "batch" in r:
            b = r["batch"]
            print(f"{'':7s} batch {b['batch']}: {b['frames_per_s']:.0f} frames/s  (batch 1 loop: {b['batch1_frames_per_s']:.0f} frames/s)")
        if isinstance(r.get("eager"), dict):
            e = r["eager"]
            print(f"{'':7s} eager {e['mean_ms']:6.2f} ms mean  {e['p95_ms']:6.2f} ms p95  RMSE {e['rmse_px']:.3f} px  "
                  f"-> ONNX path is {r['speedup_vs_eager']:.1f}x faster; max |ONNX - eager| centre "
                  f"{r['onnx_vs_eager_max_diff_px']:.4f} px (ONNX without box fusion: RMSE "
                  f"{r['onnx_no_fusion']['rmse_px']:.3f} px)")
        elif "eager" in r:
            print(f"{'':7s} eager {r['eager']}")
    if a.write_cards:
        from sourceseek.perception.detectors import default_model_path
        from sourceseek.perception.training import model_card_markdown

        for r in results["kinds"]:
            if r.get("name") != r["kind"]:
                continue  # only the shipped models get cards
            bench = {**r, "frames": a.frames, "background": a.background, "threads": a.threads,
                     "machine": results["machine"], "regime_backgrounds": a.regime_backgrounds,
                     "regime_frames": a.regime_frames * len(a.regime_backgrounds.split(","))}
            path = default_model_path(r["kind"])
            card = path.with_suffix(".md")
            tmp = card.with_suffix(".md.tmp")
            tmp.write_text(model_card_markdown(r["kind"], path, bench), encoding="utf-8")
            os.replace(tmp, card)
            print(f"wrote {card}")
    if a.json:
        with open(a.json, "w") as fh:
            json.dump(results, fh, indent=2)
    return 0


if __name__ == "__main__":
    sys.exit(main())
