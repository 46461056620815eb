#!/usr/bin/env python
"""Renderer and dataset-export benchmarks (one process, one core).

1. Frames/s for one 60 x 100 frame (scale 1 and 2), ``Camera.render`` vs a naive renderer
   that rebuilds the whole frame every time (background copy + obstacle + source + sprite
   signed-distance compositing over every pixel) -- same picture, same process.
2. Per-frame cost of the disturbances (occlusion bubbles, Gaussian noise, blur).
3. Dataset generation rate including PNG encoding and atomic writes (``export_dataset``).
4. Sub-pixel accuracy: centroid error of |render - render without robot| vs p, for this
   renderer and for the same sprite snapped to the nearest render pixel.
5. The camera model (``--degrade``): frames/s at scale 2 for each effect, the presets and
   everything on, interleaved in chunks with the clean ``Camera.render`` baseline (the ratio is
   robust to the machine's load; wall and process CPU time both reported); ``harsh`` and
   everything on also through ``camera_pipeline.py`` as it was before the 2026-12-20 speed-up
   (commit 50606bd, loaded from git into the same process; frames checked byte-identical); everything on
   batched (``Camera.render_many``, 64 frames a call) and over 16 cameras one frame each (``render_frames``,
   the lockstep sweep's pattern) against single frames on the same cameras (``--only batch``: just these, with
   the same rows through main's ``camera_pipeline.py`` before session 10 (``MAIN_REV``) interleaved, per-round
   CPU-time ratios against it; ``--baselines sessions`` adds sessions 6, 5 and 4's).
6. The camera model's regions: the robot's contrast-to-noise ratio on open ground, in the shadow
   band and in the haze band.

7. ``--only jpeg_sensitivity``: frames everything on with the robot window's blur moved by one float32 ulp
   (what regrouping its sums would do) against the frames as they are: how often JPEG turns that into a
   difference of more than one grey level.

Usage: ``python benchmarks/bench_render.py [--quick] [--only camera_model|batch|jpeg_sensitivity]``
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np  # noqa: E402

from sourceseek.world import (Camera, NoiseSpec, OcclusionSpec, free_map_positions, paper_scenario,  # noqa: E402
                              parse_degrade)
from sourceseek.world import render as R  # noqa: E402
from sourceseek.world.dataset import export_dataset  # noqa: E402

SC = paper_scenario()


def naive_render(cam: Camera, p) -> np.ndarray:
    """The same image, rebuilt from scratch over the full frame (no cached layer, no patch)."""
    img = cam.background_rgb.astype(np.float32)
    img = cam._build_static(img)
    X, Y = np.meshgrid(cam._xc, cam._yc)
    g, s = cam.sprite, cam.scale
    dx, dy = X - p[0], Y - p[1]
    d_seg = np.hypot(np.maximum(np.abs(dx) - g.half_len, 0.0), dy)
    a_out = np.clip(0.5 - (d_seg - g.beam_radius - g.outline) * s, 0, 1)[..., None]
    a_hull = np.clip(0.5 - (d_seg - g.beam_radius) * s, 0, 1)[..., None]
    a_deck = np.clip(0.5 - (np.hypot(dx, dy) - g.deck_radius) * s, 0, 1)[..., None]
    img = img + (R.OUTLINE_RGB - img) * a_out
    img = img + (R.HULL_RGB - img) * a_hull
    img = img + (R.DECK_RGB - img) * a_deck
    return (np.clip(img, 0, 255) + 0.5).astype(np.uint8)


def rate(fn, n: int) -> float:
    fn(0)
    t = time.perf_counter()
    for i in range(n):
        fn(i)
    return n / (time.perf_counter() - t)


def centroid_err(cam: Camera, pts, snap: bool) -> np.ndarray:
    base = cam.render(None).astype(float)
    ii, jj = np.indices(base.shape[:2])
    errs = []
    for p in pts:
        q = (np.floor(np.asarray(p) * cam.scale) + 0.5) / cam.scale if snap else p
        d = np.abs(cam.render(q).astype(float) - base).sum(axis=2)
        c = np.array([((jj + 0.5) / cam.scale * d).sum(), ((ii + 0.5) / cam.scale * d).sum()]) / d.sum()
        errs.append(np.hypot(*(c - p)))
    return np.asarray(errs)


CAMERA_MODEL_VARIANTS = {  # single effects at the harsh preset's levels, then the presets and everything on
    "motion_blur=8ms": "motion_blur=8ms", "defocus=0.8": "defocus=0.8", "noise=15": "noise=15",
    "light/contrast/haze/glare/shadow/haze_band": "low_light=0.6,contrast=0.8,haze=0.2,glare=0.3,shadow=0.5,haze_band=0.5",
    "texture=cracked_land": "texture=cracked_land", "occlusion=3": "occlusion=3", "jpeg=40": "jpeg=40",
    "mild": "mild", "harsh": "harsh",
    "ALL but JPEG (harsh,occlusion=3,texture=cracked_land,jpeg=off)": "harsh,occlusion=3,texture=cracked_land,jpeg=off",
    "ALL (harsh,occlusion=3,texture=cracked_land)": "harsh,occlusion=3,texture=cracked_land",
}


BEFORE_REV = "50606bd"  # main before the camera model's per-frame speed-up (2026-12-20)
SESSION4_REV = "46ad301"  # main before session 5's chunk renderer (2026-12-20): session 4's batch path
SESSION5_REV = "f066b8b"  # main before session 6's batched robot windows (2026-12-20): session 5's chunk renderer
SESSION6_REV = "bd1ac32"  # main before session 7's changes (2026-12-20): session 6's batched robot windows
MAIN_REV = "ce6736b"  # main before session 10's renderer changes (2026-12-21): sessions 7-9's code


def pipeline_before(rev: str = BEFORE_REV):
    """``sourceseek.world.camera_pipeline`` as it was at ``rev``, loaded from git into this
    process (None outside a git checkout that has it), so before and after run interleaved."""
    import subprocess
    import types

    root = os.path.join(os.path.dirname(os.path.abspath(__file__)), "..")
    try:
        src = subprocess.run(["git", "-C", root, "show", f"{rev}:src/sourceseek/world/camera_pipeline.py"],
                             capture_output=True, text=True, check=True).stdout
    except (OSError, subprocess.CalledProcessError):
        return None
    mod = types.ModuleType(f"sourceseek.world._camera_pipeline_{rev}")
    mod.__package__ = "sourceseek.world"
    exec(compile(src, f"camera_pipeline.py@{rev}", "exec"), mod.__dict__)
    return mod


def interleaved_rates(fns: dict, rounds: int, chunk: int) -> dict:
    """frames/s (wall, CPU) of each ``fn(i)``, run in turns of ``chunk`` frames for ``rounds``
    rounds so that a change in machine load hits them alike. A ``fn`` with an attribute ``frames``
    renders that many frames (i .. i + frames - 1) per call (a batch)."""
    tot = {k: [0.0, 0.0, 0] for k in fns}
    turns: dict = {k: [] for k in fns}
    i = 0
    for fn in fns.values():
        fn(0)
    for _ in range(rounds):
        for k, fn in fns.items():
            per = getattr(fn, "frames", 1)
            calls = max(1, chunk // per)
            w0, c0 = time.perf_counter(), time.process_time()
            for _ in range(calls):
                fn(i)
                i += per
            tot[k][0] += time.perf_counter() - w0
            c = time.process_time() - c0
            tot[k][1] += c
            tot[k][2] += calls * per
            turns[k].append(calls * per / c if c > 0 else float("inf"))
    interleaved_rates.turns = {k: sorted(v) for k, v in turns.items()}  # per-turn CPU frames/s, ascending
    interleaved_rates.rounds = {k: [1.0 / r for r in v] for k, v in turns.items()}  # per-turn CPU s per frame, in order
    return {k: (n / w, n / c) for k, (w, c, n) in tot.items()}


BATCH = 64  # frames per Camera.render_many call in the batched rows
N_CAMERAS = 16  # cameras (seeds) in the lockstep-like rows: one frame of each per step, as a sweep's robots


def batched(fn, frames: int):
    fn.frames = frames
    return fn


def batch_rows(pts, revs=(MAIN_REV,)) -> dict:
    """Everything on, the batched path against the single-frame path on the same camera(s): one camera
    rendering batches of BATCH frames (``Camera.render_many``), and N_CAMERAS cameras of different
    seeds one frame each per call (``render_frames``, the lockstep sweep's pattern) against a loop of
    ``Camera.render``; frames checked byte-identical first."""
    from sourceseek.world import render_frames

    text = CAMERA_MODEL_VARIANTS["ALL (harsh,occlusion=3,texture=cracked_land)"]
    cam = Camera(SC, background="ocean2", scale=2, seed=1, degrade=parse_degrade(text))
    cams = [Camera(SC, background="ocean2", scale=2, seed=100 + c, degrade=parse_degrade(text))
            for c in range(N_CAMERAS)]
    n = len(pts)

    def many(i):
        return cam.render_many([pts[(i + m) % n] for m in range(BATCH)], list(range(i, i + BATCH)))

    def step(i):
        return render_frames([(c, pts[(i + m) % n], i, None) for m, c in enumerate(cams)])

    def step_loop(i):
        return [c.render(pts[(i + m) % n], i) for m, c in enumerate(cams)]

    for i in (0, 7 * BATCH):
        assert all(np.array_equal(a, cam.render(pts[(i + m) % n], i + m)) for m, a in enumerate(many(i)))
        assert all(np.array_equal(a, b) for a, b in zip(step(i), step_loop(i)))
    rows = {
        "ALL, single frames (Camera.render), seed 1 camera": lambda i: cam.render(pts[i % n], i),
        f"ALL, batched: Camera.render_many, {BATCH} frames a call (frames checked equal)": batched(many, BATCH),
        f"ALL, {N_CAMERAS} cameras one frame each: loop of Camera.render": batched(step_loop, N_CAMERAS),
        f"ALL, {N_CAMERAS} cameras one frame each: render_frames (frames checked equal)": batched(step, N_CAMERAS),
    }
    for rev in revs:  # the same rows through earlier code, same cameras
        rows.update(_rows_through(rev, cam, cams, pts, many, step))
    return rows


_REV_NAMES = {SESSION4_REV: "session 4", SESSION5_REV: "session 5", SESSION6_REV: "session 6", MAIN_REV: "main"}


def _rows_through(rev: str, cam, cams, pts, many, step) -> dict:
    """batch_rows' single, batched and render_frames rows through ``camera_pipeline.py`` at ``rev`` (loaded from
    git into this process) on the same cameras, frames checked byte-identical to the current code's first."""
    rows: dict = {}
    n = len(pts)
    old = pipeline_before(rev)
    if old is not None:
        o1 = old.DegradedRenderer(cam, cam.degrade, cam.seed)
        os_ = [old.DegradedRenderer(c, c.degrade, c.seed) for c in cams]

        def req(o, i, k):
            p = pts[i % n]
            return o._sample_list(p[0], p[1], *o.default_velocity(k))

        def old_single(i):
            return o1.render(req(o1, i, i), i)

        def old_many(i):
            return o1.render_many([(req(o1, i + m, i + m), i + m) for m in range(BATCH)])

        def old_step(i):
            return old.render_requests([(o, req(o, i + m, i), i) for m, o in enumerate(os_)])

        for i in (0, 7 * BATCH):
            assert np.array_equal(old_many(i), many(i)) and np.array_equal(old_single(i), cam.render(pts[i % n], i))
            assert all(np.array_equal(a, b) for a, b in zip(old_step(i), step(i)))
        name = _REV_NAMES.get(rev, rev)
        rows.update({
            f"ALL, single frames, {name} ({rev}, frames checked equal)": old_single,
            f"ALL, batched {BATCH} a call, {name} ({rev}, frames checked equal)": batched(old_many, BATCH),
            f"ALL, {N_CAMERAS} cameras render_frames, {name} ({rev}, frames checked equal)": batched(old_step, N_CAMERAS),
        })
    return rows


def jpeg_sensitivity(pts, n: int = 2000) -> None:
    """How a float rounding change before the sensor reaches the pixels through JPEG: everything on, ``n`` frames
    batched, then again with every robot-window blur output (SeparableKernel.apply_small_cf, the single-frame
    path's) moved by one float32 ulp up or down or left (seeded, 1/3 each, as a regrouped sum would); report how
    many frames differ and by how much."""
    import sourceseek.world.camera_pipeline as CP

    text = CAMERA_MODEL_VARIANTS["ALL (harsh,occlusion=3,texture=cracked_land)"]
    frames = [pts[m % len(pts)] for m in range(n)]
    ref = Camera(SC, background="ocean2", scale=2, seed=1, degrade=parse_degrade(text)).render_many(frames, list(range(n)))
    rng = np.random.default_rng(5)
    orig = CP.SeparableKernel.apply_small_cf

    def nudged(self, x):
        y = orig(self, x)
        return np.nextafter(y, y + rng.integers(-1, 2, y.shape).astype(np.float32) * np.float32(1e3)).astype(np.float32)

    CP.SeparableKernel.apply_small_cf = nudged
    try:  # frame by frame (the path that calls apply_small_cf)
        cam = Camera(SC, background="ocean2", scale=2, seed=1, degrade=parse_degrade(text))
        got = np.stack([cam.render(p, k) for k, p in enumerate(frames)])
    finally:
        CP.SeparableKernel.apply_small_cf = orig
    d = np.abs(ref.astype(np.int16) - got).reshape(n, -1).max(axis=1)
    print(f"## JPEG sensitivity: {n} frames everything on, robot window nudged by 1 ulp: {(d > 0).sum()} frames differ, "
          f"{(d > 1).sum()} by more than 1 grey level (max {d.max()}); share of pixels that differ "
          f"{(ref != got).mean():.2e}")


def bench_camera_model(pts, rounds: int) -> None:
    print("## 5. camera model, scale 2, background ocean2, seed 1 (frames/s: wall | CPU; ratio = wall time per frame "
          "/ clean Camera.render's, same process, interleaved)")
    clean = Camera(SC, background="ocean2", scale=2)
    legacy = Camera(SC, background="ocean2", scale=2, occlusion=OcclusionSpec(count=3),
                    noise=NoiseSpec(gaussian_std=8.0, salt_pepper=0.01, blur_sigma_px=0.5, brightness=10, contrast=1.1))
    fns = {"clean Camera.render (baseline)": lambda i: clean.render(pts[i % len(pts)], i),
           "legacy NoiseSpec all disturbances": lambda i: legacy.render(pts[i % len(pts)], i)}
    builds = {}
    for name, text in CAMERA_MODEL_VARIANTS.items():
        t = time.perf_counter()
        cam = Camera(SC, background="ocean2", scale=2, seed=1, degrade=parse_degrade(text))
        cam.render(pts[0], 0)
        builds[name] = time.perf_counter() - t
        fns[name] = (lambda c: (lambda i: c.render(pts[i % len(pts)], i)))(cam)
    before = pipeline_before()
    if before is not None:
        for name in ("harsh", "ALL (harsh,occlusion=3,texture=cracked_land)"):
            cam = Camera(SC, background="ocean2", scale=2, seed=1, degrade=parse_degrade(CAMERA_MODEL_VARIANTS[name]))
            old = before.DegradedRenderer(cam, cam.degrade, cam.seed)
            old_fn = (lambda c, o: (lambda i: o.render(o.exposure_samples(pts[i % len(pts)], o.default_velocity(i)),
                                                       i)))(cam, old)
            for i in range(50):  # the same frames, byte for byte
                assert np.array_equal(old_fn(i), cam.render(pts[i % len(pts)], i)), (name, i)
            fns[f"{name}, before ({BEFORE_REV}: the same camera, frames checked equal)"] = old_fn
    fns.update(batch_rows(pts))
    res = interleaved_rates(fns, rounds, 128)
    base_wall = res["clean Camera.render (baseline)"][0]
    for name, (wall, cpu) in res.items():
        b = f", camera build + first frame {builds[name] * 1e3:.0f} ms" if name in builds else ""
        print(f"{name}: {wall:,.0f} | {cpu:,.0f} frames/s, {base_wall / wall:.2f}x the clean frame's time "
              f"({1e6 / wall - 1e6 / base_wall:,.0f} us over it){b}")


def region_contrast() -> None:
    """The robot's contrast-to-noise ratio along y = 20 px (the paper's start-to-source route passes
    these x) under the presets: signal = RMS over the sprite's footprint of |frame - frame without
    robot| before the sensor; noise = the sensor's std at the local background level."""
    import dataclasses

    print("## 6. regions: robot contrast-to-noise along y = 20 px (x: open ground 15, shadow band 42, haze band 75)")
    for bg in ("grassland", "cracked_land", "ocean1", "ocean2"):
        cells = []
        for preset in ("mild", "harsh"):
            m = parse_degrade(preset)
            quiet = dataclasses.replace(m, noise=parse_degrade("clean").noise, jpeg=parse_degrade("clean").jpeg,
                                        motion_blur=parse_degrade("clean").motion_blur)
            cam = Camera(SC, background=bg, scale=2, seed=1, degrade=quiet)
            pipe = cam.pipeline()
            a_, b_ = m.noise.variance_coefficients()
            out = []
            for x in (15.0, 42.0, 75.0):
                with_r = pipe.pre_noise(np.array([[x, 20.0]]), 0)[0][:cam.height, :cam.width].copy()
                without = pipe.pre_noise(None, 0)[0][:cam.height, :cam.width]
                cov = cam.robot_coverage((x, 20.0)) > 0.5
                sig = np.sqrt((((with_r - without) ** 2).sum(axis=2))[cov].mean() / 3)
                noise = np.sqrt(a_ * without[cov].mean() + b_)
                out.append(sig / noise)
            cells.append(f"{preset} " + " / ".join(f"{v:.1f}" for v in out))
        print(f"{bg}: " + "; ".join(cells))


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--only", choices=["camera_model", "batch", "jpeg_sensitivity"], default=None)
    ap.add_argument("--baselines", choices=["main", "sessions"], default="main",
                    help="--only batch: earlier code interleaved: main before session 10 (default), or also "
                         "sessions 6, 5 and 4's")
    ap.add_argument("--rounds", type=int, default=None, help="--only batch: rounds (default 30, 5 with --quick)")
    args = ap.parse_args()
    nf = 2000 if args.quick else 20000
    rng = np.random.default_rng(0)
    pts = free_map_positions(SC, 4096, rng)
    if args.only == "batch":  # the batched rows against the clean frame and single frames only
        print("## 5b. camera model, everything on, scale 2: batched vs single frames (frames/s: wall | CPU)")
        print(f"({time.strftime('%H:%M:%S', time.gmtime())} UTC, load average at the start: "
              f"{', '.join(f'{x:.1f}' for x in os.getloadavg())})")
        clean = Camera(SC, background="ocean2", scale=2)
        fns = {"clean Camera.render (baseline)": lambda i: clean.render(pts[i % len(pts)], i)}
        revs = (MAIN_REV,) if args.baselines == "main" else (MAIN_REV, SESSION6_REV, SESSION5_REV, SESSION4_REV)
        fns.update(batch_rows(pts, revs))
        rounds = args.rounds or (5 if args.quick else 30)
        res = interleaved_rates(fns, rounds, 128)
        base = "clean Camera.render (baseline)"
        base_wall, base_cpu = res[base]
        turns = interleaved_rates.turns
        print("(CPU columns: over all turns; median turn; best turn)")
        for name, (wall, cpu) in res.items():
            t = turns[name]
            print(f"{name}: {wall:,.0f} | {cpu:,.0f} | {t[len(t) // 2]:,.0f} | {t[-1]:,.0f} frames/s, "
                  f"{base_cpu / cpu:.2f}x the clean frame's CPU time, per-round ratio median "
                  f"{np.median(np.asarray(interleaved_rates.rounds[name]) / interleaved_rates.rounds[base]):.2f}x")
        rounds = {k: np.asarray(v) for k, v in interleaved_rates.rounds.items()}
        for rev in revs:
            name = _REV_NAMES[rev]
            for label, cur, prev in (
                    ("single frames", "ALL, single frames (Camera.render), seed 1 camera",
                     f"ALL, single frames, {name} ({rev}, frames checked equal)"),
                    ("batched", f"ALL, batched: Camera.render_many, {BATCH} frames a call (frames checked equal)",
                     f"ALL, batched {BATCH} a call, {name} ({rev}, frames checked equal)"),
                    ("render_frames", f"ALL, {N_CAMERAS} cameras one frame each: render_frames (frames checked equal)",
                     f"ALL, {N_CAMERAS} cameras render_frames, {name} ({rev}, frames checked equal)")):
                if prev in rounds:  # CPU time per frame, this code / the earlier code's, turn by turn in the same rounds
                    r = rounds[cur] / rounds[prev]
                    print(f"{label}: CPU time per frame vs {name} ({rev}), per-round ratio median "
                          f"{np.median(r):.3f} (quartiles {np.percentile(r, 25):.3f}-{np.percentile(r, 75):.3f}); "
                          f"over all turns {rounds[cur].sum() / rounds[prev].sum():.3f}")
        print(f"(load average at the end: {', '.join(f'{x:.1f}' for x in os.getloadavg())})")
        return
    if args.only == "jpeg_sensitivity":
        jpeg_sensitivity(pts, 500 if args.quick else 2000)
        return
    if args.only == "camera_model":
        bench_camera_model(pts, 5 if args.quick else 30)
        region_contrast()
        return
    print("## 1. one frame, 60 x 100 map")
    for scale in (1, 2):
        cam = Camera(SC, background="grassland", scale=scale)
        p0 = pts[7]
        assert np.array_equal(cam.render(p0), naive_render(cam, p0)), "naive baseline must draw the same image"
        fast = rate(lambda i: cam.render(pts[i % len(pts)]), nf)
        slow = rate(lambda i: naive_render(cam, pts[i % len(pts)]), max(200, nf // 20))
        print(f"scale {scale} ({cam.image_shape[1]}x{cam.image_shape[0]}): Camera.render {fast:,.0f} frames/s, "
              f"naive full-frame {slow:,.0f} frames/s, ratio {fast / slow:.1f}x")
    print("## 2. disturbances, scale 2")
    variants = {
        "clean": {},
        "occlusion 3 bubbles r 8": {"occlusion": OcclusionSpec(count=3)},
        "gaussian noise 8": {"noise": NoiseSpec(gaussian_std=8.0)},
        "blur 0.5 px": {"noise": NoiseSpec(blur_sigma_px=0.5)},
        "all (occl + noise + s&p + blur + b/c)": {
            "occlusion": OcclusionSpec(count=3),
            "noise": NoiseSpec(gaussian_std=8.0, salt_pepper=0.01, blur_sigma_px=0.5, brightness=10, contrast=1.1)},
    }
    for name, kw in variants.items():
        cam = Camera(SC, background="ocean2", scale=2, **kw)
        r = rate(lambda i: cam.render(pts[i % len(pts)], i), max(500, nf // 5))
        print(f"{name}: {r:,.0f} frames/s")
    print("## 3. dataset export incl. PNG writing (scale 2, 4 paper backgrounds, mild noise)")
    n = 200 if args.quick else 1000
    with tempfile.TemporaryDirectory() as d:
        t = time.perf_counter()
        export_dataset(os.path.join(d, "ds"), n=n, seed=0, progress=False)
        el = time.perf_counter() - t
        size = sum(os.path.getsize(os.path.join(r, f)) for r, _, fs in os.walk(d) for f in fs)
        t = time.perf_counter()
        export_dataset(os.path.join(d, "ds"), n=n, seed=0, progress=False)
        el_resume = time.perf_counter() - t
    print(f"export_dataset n={n}: {n / el:,.0f} images/s ({el:.1f} s, {size / n / 1024:.1f} KiB/image); "
          f"resume over a complete dataset: {n / el_resume:,.0f} images/s")
    print("## 4. sub-pixel accuracy: centroid of |with - without robot| vs p (map px), 300 random free positions")
    far = pts[(np.hypot(pts[:, 0] - 90, pts[:, 1] - 30) > 11) & (np.hypot(pts[:, 0] - 50, pts[:, 1] - 30) > 9)][:300]
    for bg in (0, 255, 120):
        for scale in (1, 2, 4):
            cam = Camera(SC, background=np.full((60, 100, 3), bg, np.uint8), scale=scale)
            e = centroid_err(cam, far, snap=False)
            es = centroid_err(cam, far, snap=True)
            print(f"uniform bg {bg:3d}, scale {scale}: sub-pixel RMS {np.sqrt(np.mean(e ** 2)):.4f} max {e.max():.4f} | "
                  f"snapped to render pixels RMS {np.sqrt(np.mean(es ** 2)):.4f} max {es.max():.4f}")
    bench_camera_model(pts, 5 if args.quick else 30)
    region_contrast()


if __name__ == "__main__":
    main()
