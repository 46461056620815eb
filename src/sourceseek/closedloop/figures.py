"""Every figure of a run (the one home of plotting; matplotlib is imported on first use). All axes in map px.

- :func:`plot_trajectory`: a simulated run on the map, the path coloured by the mode q
  (``SimulationResult.plot``);
- :func:`plot_paper_trajectory` (Fig. 4): the camera's background with obstacle and source, the
  true path (solid) and the perceived path (dashed, coloured by the model the ECA chose)
  (``ClosedLoopResult.plot``);
- :func:`plot_xy_vs_time` (Fig. 2): perceived vs true x(t) and y(t), with zoomed insets;
- :func:`plot_camera_snapshots` (Fig. 5): the camera view at several instants with the estimate;
- :func:`write_animation`: a GIF of the camera view with the estimate, the chosen model and q;
- :func:`map_axes`, :func:`draw_obstacles`: the map's axes and the obstacles with their coverings.

The files of a run (these figures among them) are written by :func:`sourceseek.closedloop.outputs.write_outputs`.
"""

from __future__ import annotations

import io
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from ..io import atomic_save_figure, atomic_write_bytes, new_figure

if TYPE_CHECKING:  # annotations only: the results' .plot() import this module
    from ..world.scenario import Scenario
    from .camera import ClosedLoopResult
    from .simulate import SimulationResult

__all__ = ["MODEL_COLOURS", "plot_trajectory", "plot_paper_trajectory", "plot_xy_vs_time", "plot_camera_snapshots",
           "write_animation",
           "save_figure", "map_axes", "draw_obstacles"]

MODEL_COLOURS = {"yolo": "tab:blue", "rtdetr": "tab:green", "fused": "tab:cyan", "exact": "tab:gray",
                 "noisy": "tab:purple", "odometry": "tab:brown"}
"""Perceived-path colours by the model that produced each estimate (the paper's Fig. 4: blue YOLOv10, green RT-DETR)."""


def _figure(figsize: tuple[float, float], pyplot: bool):
    """A new Figure: pyplot's (shown by the user's backend, which is left as it is) or, with ``pyplot=False``,
    a bare one that touches no backend (:func:`sourceseek.io.new_figure`: what the file writers draw on)."""
    if not pyplot:
        return new_figure(figsize)
    import matplotlib.pyplot as plt

    return plt.figure(figsize=figsize)


def save_figure(fig, path: Path, dpi: int = 130) -> Path:
    """Save ``fig`` to ``path`` atomically (format from the suffix) and close it
    (:func:`sourceseek.io.atomic_save_figure`)."""
    return atomic_save_figure(fig, path, dpi=dpi)


def _frame_models(result: ClosedLoopResult) -> np.ndarray:
    """The model of each frame; frames of a measurement that is no perception ("noisy") get its name."""
    models = np.array(result.frames.model, dtype=object)
    models[models == ""] = result.options.detector
    return models.astype(str)


def _dither_average(result: ClosedLoopResult) -> np.ndarray | None:
    """The true path (px) averaged over one dither period 2*pi/omega (a moving mean), or None
    when the run is shorter than a period."""
    t = result.sim.t
    P = result.sim.position_px
    if t.size < 3:
        return None
    dt = float(np.median(np.diff(t)))
    n = int(round(2 * np.pi / result.scenario.controller.omega / max(dt, 1e-12)))
    if n < 2 or P.shape[0] <= n:
        return None
    c = np.cumsum(np.vstack([np.zeros((1, 2)), P]), axis=0)
    return (c[n:] - c[:-n]) / n


def _short(text: str, most: int = 48) -> str:
    return text if len(text) <= most else text[:most - 1] + "…"


def camera_condition(result: ClosedLoopResult) -> str:
    """The run's camera in a few words: "no camera" (exact, noisy, odometry), "camera " and a preset's name
    ("camera clean", "camera harsh") or else the camera model's text, or under a schedule its segments by name
    ("camera schedule clean;8s=harsh;16s=clean"); cut to 48 characters after "camera "."""
    if result.camera is None:
        return "no camera"
    from ..world.camera_model import PRESETS

    def name(model, fallback: str) -> str:
        text = model.to_text()
        return next((k for k, m in PRESETS.items() if m.to_text() == text), fallback or text)

    deg = result.scenario.degrade
    sched = deg.camera_schedule
    if sched is None:
        return "camera " + _short(name(deg.base_model, ""))
    segs = [name(g.model, g.label) if i == 0 else f"{g.start_s:g}s={name(g.model, g.label)}"
            for i, g in enumerate(sched.segments)]
    return "camera schedule " + _short(";".join(segs))


def trajectory_title(result: ClosedLoopResult) -> str:
    """Fig. 4's title, two lines: the controller, the loop's preset, the position source and its rate, the background
    and the occlusion bubbles; then the camera (:func:`camera_condition`), the loop settings given over the preset
    (odometry_scale=1.2, ...) and the outcome. The robust and the paper's loop, and degraded cameras, are told apart
    by it; each line fits the figure's width (about 100 characters)."""
    s = result.summary()
    loop = s["loop"]
    over = [f"{k}={v:g}" if isinstance(v, float) else f"{k}={v}" for k, v in loop["overrides"].items()]
    outcome = "collided" if s["collided"] else "reached" if s["reached"] else "not reached"
    jumps = f"{s['jumps']} jump{'' if s['jumps'] == 1 else 's'}"
    return (f"{s['controller']} controller, {loop['preset']} loop, {s['detector']} perception @ "
            f"{s['camera_rate_hz']:g} Hz on {s['background']}{' + occlusion' if s['occlusion'] else ''}\n"
            f"{_short(', '.join([camera_condition(result), *over]), 72)}: {outcome}, {jumps}")


def plot_paper_trajectory(result: ClosedLoopResult, ax=None, *, title: str | None = None,
                          gated_as_dots: bool | None = None):
    """Fig. 4: background, obstacle, source region, true path (solid), perceived path
    (dashed, coloured by the detector that produced each frame's estimate). ``gated_as_dots``: the
    estimates the innovation gate rejected are drawn as faint dots, not joined into the path (default: whenever
    the gate rejected any, and always under a camera-condition schedule; the controller never used them, so the
    dashed path is what it was given)."""
    from matplotlib.patches import Circle

    sc = result.scenario
    if ax is None:
        ax = _figure((7.5, 4.8), pyplot=True).subplots()
    if result.camera is not None:
        ax.imshow(result.camera.static_layer, extent=(0, sc.map.width, sc.map.height, 0), interpolation="bilinear")
    else:
        ax.add_patch(Circle(sc.source.center, sc.source.radius, color="gold", alpha=0.5, zorder=1))
    draw_obstacles(ax, sc, disc_colour=None if result.camera is not None else "0.25", diamond_colour="w",
                   ls=":", lw=0.8)
    P = result.sim.position_px
    ax.plot(P[:, 0], P[:, 1], color="k", lw=0.5, alpha=0.6, zorder=3, label="true path (with dither)")
    Pm = _dither_average(result)
    if Pm is not None:
        import matplotlib.patheffects as pe

        ax.plot(Pm[:, 0], Pm[:, 1], color="w", lw=1.6, zorder=5, label="true path, dither-averaged",
                path_effects=[pe.Stroke(linewidth=3.0, foreground="k"), pe.Normal()])
    if result.sim.frames is not None and result.sim.frames.n_frames:
        fa = result.sim.frames.arrays()
        M = fa["measured_px"]
        models = _frame_models(result)
        ok = np.isfinite(M[:, 0])
        if gated_as_dots is None:
            gated_as_dots = getattr(result, "camera_schedule", None) is not None or bool(np.any(fa["gated"]))
        gated = fa["gated"] if gated_as_dots else np.zeros_like(ok)
        for name in dict.fromkeys(models[ok]):
            sel = ok & (models == name)
            # dashed: consecutive frames of the same model joined; gaps where another model ran
            Y = np.where((sel & ~gated)[:, None], M, np.nan)
            extra = f", {int((sel & gated).sum())} gated: dots" if gated_as_dots else ""
            ax.plot(Y[:, 0], Y[:, 1], ls="--", lw=0.9, marker=".", ms=1.8, alpha=0.85,
                    color=MODEL_COLOURS.get(name, "m"), zorder=4,
                    label=f"perceived ({name}, {int(sel.sum())} frames{extra})")
            if gated_as_dots and (sel & gated).any():
                G = M[sel & gated]
                ax.plot(G[:, 0], G[:, 1], ".", ms=2.5, alpha=0.45, color=MODEL_COLOURS.get(name, "m"), zorder=4)
        miss = ~ok
        if miss.any():
            T = fa["true_px"][miss]
            ax.plot(T[:, 0], T[:, 1], "x", color="r", ms=3, zorder=5, label=f"no estimate ({int(miss.sum())})")
    ax.plot(*result.sim.start_px, "w^", mec="k", ms=7, zorder=6, label="start")
    _mark_segments(ax, result)
    map_axes(ax, sc)
    ax.set_title(title or trajectory_title(result), fontsize=9)
    ax.legend(loc="lower left", fontsize=7, ncol=2, framealpha=0.8)
    return ax


def plot_xy_vs_time(result: "ClosedLoopResult | SimulationResult", *, pyplot: bool = True):
    """Fig. 2: perceived vs true x(t) and y(t) (px), each with a zoomed inset. Takes a closed-loop
    run or a simulated one with a sampled measurement. Returns a new pyplot Figure, or with ``pyplot=False``
    a bare one that touches no matplotlib backend (for writing it to a file)."""
    fig = _figure((7.5, 5.5), pyplot)
    axes = fig.subplots(2, 1, sharex=True)
    sim = getattr(result, "sim", result)
    t = sim.t
    P = sim.position_px
    fa = sim.frames.arrays() if sim.frames is not None else None
    for i, (ax, lab) in enumerate(zip(axes, ("x", "y"))):
        ax.plot(t, P[:, i], "k-", lw=0.8, label=f"true {lab}")
        if fa is not None and fa["t"].size:
            ax.plot(fa["t"], fa["measured_px"][:, i], ".", ms=2, color="tab:orange", label=f"perceived {lab}")
        ax.set_ylabel(f"{lab} (px)")
        ax.legend(loc="upper left", fontsize=7)
        if fa is not None and fa["t"].size > 10:
            mid = fa["t"].size // 2
            w = max(5, fa["t"].size // 40)
            sl = slice(mid - w, mid + w)
            ins = ax.inset_axes([0.62, 0.08, 0.35, 0.42])
            tt = fa["t"][sl]
            sel = (t >= tt[0]) & (t <= tt[-1])
            ins.plot(t[sel], P[sel, i], "k-", lw=0.8)
            ins.plot(tt, fa["measured_px"][sl, i], ".", ms=3, color="tab:orange")
            ins.tick_params(labelsize=6)
            ins.set_title(f"zoom t = {tt[0]:.2f}..{tt[-1]:.2f} s", fontsize=6)
    axes[-1].set_xlabel("t (s)")
    s = result.summary()
    rmse = s.get("perception_rmse_px", s.get("measurement_rmse_px"))
    fig.suptitle(f"{s.get('detector') or s['measurement']['kind']}: perception RMSE along the path "
                 f"{'n/a' if rmse is None else f'{rmse:.3f} px'}", fontsize=9)
    fig.tight_layout()
    return fig


def _mark_segments(ax, result) -> None:
    """Under a camera-condition schedule: where the robot was when each segment began (a diamond on the
    dither-averaged true path, labelled with the time and the segment's camera; a ramp's inner steps small and
    unlabelled)."""
    sched = getattr(result, "camera_schedule", None)
    if sched is None:
        return
    t, P = np.asarray(result.sim.t, dtype=float), result.sim.position_px
    Pm = _dither_average(result)  # on the dither-averaged path where there is one (the moving mean's centre)
    half = 0 if Pm is None else (len(P) - len(Pm)) // 2
    first = True
    for seg in sched.segments[1:]:
        if not t.size or seg.start_s > t[-1]:
            continue
        k = min(int(np.searchsorted(t, seg.start_s)), len(t) - 1)
        x, y = P[k] if Pm is None else Pm[min(max(k - half, 0), len(Pm) - 1)]
        step = (seg.name or "").rsplit(" ", 1)[-1].split("/")  # a ramp's step "k/n": only its ends get a label
        inner = len(step) == 2 and step[0] not in ("1", step[1])
        ax.plot(x, y, "D", color="orange", mec="k", ms=3 if inner else 6, zorder=7,
                label="segment boundary" if first else None)
        if not inner:
            ax.annotate(f"{seg.start_s:g} s: {seg.label}", (x, y), xytext=(4, -8), textcoords="offset points",
                        fontsize=6.5, color="w", zorder=7,
                        bbox=dict(boxstyle="round,pad=0.15", fc="k", alpha=0.55, lw=0))
        first = False


def _rerender(cam, fa, i: int, p):
    """Frame ``i`` as the loop took it: rendering is a pure function of the state; a motion-blurred frame
    also of the robot's velocity at the frame, which the record keeps (NaN when the camera needed none)."""
    if hasattr(cam, "at_time"):  # a camera-condition schedule: the camera of the frame's segment
        cam = cam.at_time(float(fa["t"][i]))
    v = fa["velocity_px_s"][i]
    return cam.render(p, int(fa["frame_index"][i]),
                      velocity_px_s=v if np.all(np.isfinite(v)) and cam.label_delay_s > 0 else None)


def plot_camera_snapshots(result: ClosedLoopResult, n: int, *, pyplot: bool = True):
    """Fig. 5: the camera view (with the occlusion bubbles of that frame) at ``n`` instants, with the
    true position (white circle) and the estimate (cross, coloured by model); None without a camera.
    A new pyplot Figure, or with ``pyplot=False`` a bare one that touches no matplotlib backend."""
    if result.camera is None or result.sim.frames is None or result.sim.frames.n_frames == 0:
        return None
    fa = result.sim.frames.arrays()
    models = _frame_models(result)
    k = fa["t"].size
    idx = np.linspace(0, k - 1, n + 2).astype(int)[1:-1]
    sc = result.scenario
    fig = _figure((3.2 * n, 2.4), pyplot)
    axes = fig.subplots(1, n)
    for ax, i in zip(np.atleast_1d(axes), idx):
        ax.imshow(_rerender(result.camera, fa, i, fa["true_px"][i]), extent=(0, sc.map.width, sc.map.height, 0))
        ax.plot(*fa["true_px"][i], "o", mfc="none", mec="w", ms=8)
        m = fa["measured_px"][i]
        lab = models[i]
        if np.all(np.isfinite(m)):
            ax.plot(*m, "x", color=MODEL_COLOURS.get(lab, "m"), ms=8, mew=2)
        ax.set_title(f"t = {fa['t'][i]:.2f} s, {lab if np.isfinite(m[0]) else 'no estimate'}", fontsize=8)
        ax.set_xticks([])
        ax.set_yticks([])
    fig.tight_layout()
    return fig


def write_animation(result: ClosedLoopResult, path: str | Path, *, max_frames: int = 120, fps: int = 12,
                    upscale: int = 3) -> Path | None:
    """A GIF of the camera view (re-rendered from the logged true positions: rendering is a pure
    function of the state) with the estimate (cross), the chosen model and the mode q written on
    it. Returns None when the run had no camera."""
    if result.camera is None or result.sim.frames is None or result.sim.frames.n_frames == 0:
        return None
    import imageio.v3 as iio
    from PIL import Image, ImageDraw

    cam = result.camera
    fa = result.sim.frames.arrays()
    models = _frame_models(result)
    n = fa["t"].size
    idx = np.unique(np.linspace(0, n - 1, min(n, max_frames)).astype(int))
    sol_t, q = result.sim.t, result.sim.q
    scale = cam.image_shape[1] / result.scenario.map.width
    frames = []
    for i in idx:
        p = fa["true_px"][i]
        # a robot the dither carried over the map edge is out of the camera's view: the frame shows no robot
        img = _rerender(cam, fa, i, p if result.scenario.map.contains(p) else None)
        im = Image.fromarray(img).resize((img.shape[1] * upscale, img.shape[0] * upscale), Image.NEAREST)
        d = ImageDraw.Draw(im)
        m = fa["measured_px"][i]
        s = scale * upscale
        if np.all(np.isfinite(m)):
            x, y = m * s
            col = {"yolo": (255, 140, 0), "rtdetr": (0, 200, 255)}.get(models[i], (255, 0, 255))
            d.line([(x - 6, y), (x + 6, y)], fill=col, width=2)
            d.line([(x, y - 6), (x, y + 6)], fill=col, width=2)
        qi = int(q[min(np.searchsorted(sol_t, fa["t"][i]), q.size - 1)])
        text = f"t={fa['t'][i]:5.2f}s  model={models[i] if np.isfinite(m[0]) else 'none'}  q={qi}"
        d.rectangle([0, 0, im.width, 14], fill=(0, 0, 0))
        d.text((3, 2), text, fill=(255, 255, 255))
        frames.append(np.asarray(im))
    buf = io.BytesIO()
    iio.imwrite(buf, np.stack(frames), extension=".gif", duration=1000 / fps, loop=0)
    return atomic_write_bytes(Path(path), buf.getvalue())


def map_axes(ax, scenario: "Scenario") -> None:
    """Set ``ax`` to the map's extent in px, image orientation (y down), equal aspect."""
    ax.set_xlim(0, scenario.map.width)
    ax.set_ylim(scenario.map.height, 0)
    ax.set_aspect("equal")
    ax.set_xlabel("x (px)")
    ax.set_ylabel("y (px, down)")


def draw_obstacles(ax, scenario: "Scenario", *, disc_colour: str | None = "0.25", diamond_colour: str = "k",
                   ls: str = "--", lw: float = 1.0, labels: bool = False, numbers: bool | None = None) -> None:
    """Every obstacle disc (skipped if ``disc_colour`` is None) with its covering diamond, px;
    with several obstacles each is numbered as in error messages (obstacle[i])."""
    from matplotlib.patches import Circle, Polygon

    from ..world.scenario import diamond_vertices_px

    numbers = scenario.n_obstacles > 1 if numbers is None else numbers
    for i, o in enumerate(scenario.obstacles):
        first = labels and i == 0
        if disc_colour is not None:
            ax.add_patch(Circle(o.center, o.radius, color=disc_colour, zorder=2, label="obstacle" if first else None))
        ax.add_patch(Polygon(diamond_vertices_px(o.center, scenario.covering_radius_px(i)), closed=True, fill=False,
                             ls=ls, ec=diamond_colour, lw=lw, zorder=2, label="covering diamond" if first else None))
        if numbers:
            ax.text(o.center[0], o.center[1], str(i), color="w", fontsize=7, ha="center", va="center", zorder=3)


def plot_trajectory(result: "SimulationResult", ax=None, *, title: str | None = None):
    """The run on the map (px, y down): obstacle, covering diamond, source region,
    start, and the path coloured by mode q (grey for the smooth baseline)."""
    if ax is None:
        ax = _figure((7.5, 4.8), pyplot=True).subplots()
    from matplotlib.collections import LineCollection
    from matplotlib.patches import Circle

    sc = result.scenario
    draw_obstacles(ax, sc, disc_colour="0.25", diamond_colour="k", ls="--", lw=1.0, labels=True)
    ax.add_patch(Circle(sc.source.center, sc.source.radius, color="gold", alpha=0.5, zorder=1, label="source region"))
    P = result.position_px
    q = result.q
    colors = {0: "0.4", 1: "tab:blue", 2: "tab:red"}
    segs = np.stack([P[:-1], P[1:]], axis=1)
    lc = LineCollection(segs, colors=[colors.get(int(v), "k") for v in q[:-1]], lw=0.6, zorder=3)
    ax.add_collection(lc)
    qlab = "" if sc.n_obstacles == 1 else " (nearest obstacle)"
    for v, lab in ((1, "q = 1" + qlab), (2, "q = 2" + qlab), (0, "smooth baseline")):
        if np.any(q == v):
            ax.plot([], [], color=colors[v], label=lab)
    ax.plot(*result.start_px, "k^", ms=7, zorder=4, label="start")
    ax.plot(*P[-1], "ko", mfc="none", ms=6, zorder=4, label="end")
    map_axes(ax, sc)
    s = result.summary()
    ax.set_title(title or (f"{s['controller']}: reached={s['reached']} collided={s['collided']} "
                           f"jumps={s['jumps']} min clearance {s['min_clearance_px']:.1f} px"), fontsize=9)
    ax.legend(loc="lower left", fontsize=7, ncol=3, framealpha=0.8)
    return ax
