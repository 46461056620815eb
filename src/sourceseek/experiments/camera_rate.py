"""At which camera rate does the closed loop still succeed? A threshold per loop mode, by bisection.

A **mode** is a loop preset ("paper": eq. (12), the latest estimate held, no gate; "robust": dead
reckoning and a 4 px gate), a position source (the noisy oracle, YOLOv10, RT-DETR, the hybrid ECA)
and a latency (the perception's own measured time per frame, ``"measured"``, or a fixed delay such as
the paper's Table-1 times). A camera rate **succeeds** for a mode when every start reaches the source
region with no collision within the horizon. A run whose robot drifts more than ``lost_px`` outside the
map (out of the camera's view) is stopped and counts as a failure.

The threshold is found by bisection over a ladder of rates (assuming success is monotone in the rate):
the lowest rung first (if it succeeds, the threshold is at or below it), then the highest (if it fails,
the mode fails at every rate tried), then halving the bracket. ``full_grid`` modes evaluate every rung
instead (cheap sources such as the noisy oracle), which also checks the monotonicity. Each (mode, rate,
start) run is one task for a pool of worker processes; the modes' bisections advance concurrently.
With ``fail_fast`` (default for the bisected modes) a rung stops at its first failing start: the runs of
that rung not yet started are cancelled (the rung fails either way), so its success rate counts only the
starts that ran. With ``cache`` (a JSON-lines file) every finished rung is appended as it completes and
reused by a rerun with the same settings and the same model files (a cached rung records the fingerprint of the
files its mode loads, :func:`~sourceseek.experiments.reproduce.loop_job_models`; a retrained model computes its
modes' rungs again): an interrupted study resumes.
"""

from __future__ import annotations

import json
import math
import os
import time
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, Callable, Sequence

from ..world.scenario import Scenario, paper_scenario

__all__ = ["RateMode", "RatePoint", "ModeThreshold", "camera_rate_study", "default_modes", "rate_table_markdown",
           "plot_success_vs_rate", "PAPER_LATENCY_MS", "DEFAULT_LADDER", "DEFAULT_STARTS"]

PAPER_LATENCY_MS = {"yolo": 14.33, "rtdetr": 40.52, "hybrid": 23.45}
"""Table 1 of the paper: ms per frame on their hardware."""

DEFAULT_LADDER = (0.5, 1.0, 2.0, 5.0, 10.0, 20.0, 30.0, 50.0, 75.0, 100.0)
DEFAULT_STARTS = ((8.0, 30.0), (10.0, 30.5), (10.0, 30.0), (25.0, 55.0), (60.0, 50.0), (25.0, 5.0))
"""Three starts behind the obstacle (on and just off its axis; the hardest, first, so a failing rung
stops early), two elsewhere and the paper's start (px)."""

LABELS = {"noisy": "noisy oracle", "yolo": "YOLOv10", "rtdetr": "RT-DETR", "hybrid": "hybrid (ECA)"}


@dataclass(frozen=True)
class RateMode:
    """One line of the study: loop preset, position source, latency (ms or "measured")."""

    loop: str
    detector: str
    latency_ms: Any = "measured"

    @property
    def name(self) -> str:
        lat = "measured latency" if self.latency_ms == "measured" else f"{self.latency_ms:g} ms latency"
        return f"{self.loop} / {LABELS.get(self.detector, self.detector)} / {lat}"


def default_modes(detectors: Sequence[str] = ("noisy", "yolo", "rtdetr", "hybrid"),
                  loops: Sequence[str] = ("paper", "robust")) -> list[RateMode]:
    """Each loop x detector with its measured latency, and for the detectors also the paper's."""
    out = []
    for loop in loops:
        for det in detectors:
            out.append(RateMode(loop, det, "measured"))
            if det in PAPER_LATENCY_MS:
                out.append(RateMode(loop, det, PAPER_LATENCY_MS[det]))
    return out


@dataclass(frozen=True)
class RatePoint:
    """All starts of one mode at one rate."""

    rate_hz: float
    n_starts: int
    reached: int
    collided: int
    lost: int
    worst_time_s: float | None
    frames: int
    mean_latency_ms: float
    wall_s: float
    cpu_s: float = 0.0

    @property
    def success(self) -> bool:
        return self.reached == self.n_starts and self.collided == 0

    @property
    def success_rate(self) -> float:
        return self.reached / self.n_starts if self.n_starts else 0.0


@dataclass
class ModeThreshold:
    """A mode's evaluated rates and its threshold: the lowest rate at which (and above which, on the
    evaluated rungs) every start succeeds; None = it fails at every rate tried; ``at_or_below`` is True
    when even the lowest rung succeeds (the threshold is there or lower)."""

    mode: RateMode
    points: list[RatePoint] = field(default_factory=list)
    threshold_hz: float | None = None
    at_or_below: bool = False
    monotone: bool = True

    def to_dict(self) -> dict:
        return {"mode": asdict(self.mode), "name": self.mode.name, "threshold_hz": self.threshold_hz,
                "at_or_below": self.at_or_below, "monotone": self.monotone,
                "points": [asdict(p) | {"success": p.success} for p in sorted(self.points, key=lambda p: p.rate_hz)]}


class _Search:
    """Bisection (or a full grid) over the ladder for one mode."""

    def __init__(self, ladder: Sequence[float], full: bool):
        self.ladder = list(ladder)
        self.full = full
        self.results: dict[int, bool] = {}
        self.lo, self.hi = 0, len(self.ladder) - 1
        self.done = False

    def next_index(self) -> int | None:
        if self.done:
            return None
        if self.full:
            rest = [i for i in range(len(self.ladder)) if i not in self.results]
            if not rest:
                self.done = True
                return None
            return rest[0]
        if 0 not in self.results:
            return 0
        if self.results[0]:
            self.done = True
            return None
        if self.hi not in self.results:
            return self.hi
        if not self.results[self.hi]:
            self.done = True
            return None
        if self.hi - self.lo <= 1:
            self.done = True
            return None
        return (self.lo + self.hi) // 2

    def record(self, i: int, ok: bool) -> None:
        self.results[i] = ok
        if not self.full and 0 in self.results and i not in (0, len(self.ladder) - 1):
            if ok:
                self.hi = i
            else:
                self.lo = i

    def threshold(self) -> tuple[float | None, bool, bool]:
        """(threshold Hz or None, at_or_below, monotone over the evaluated rungs)."""
        idx = sorted(self.results)
        ok = [self.results[i] for i in idx]
        monotone = all(not a or b for a, b in zip(ok, ok[1:]))
        k = None
        for pos in range(len(idx) - 1, -1, -1):  # the lowest rung from which every evaluated rung succeeds
            if not ok[pos]:
                break
            k = idx[pos]
        if k is None:
            return None, False, monotone
        return self.ladder[k], k == 0, monotone


_EST_CACHE: dict = {}


def _run_task(mode: RateMode, rate: float, start, scenario_toml: str, t_final: float, seed: int,
              models_dir: str | None, lost_px: float) -> dict:
    """One run (in a worker process). Returns a small summary."""
    import tomllib

    for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
        os.environ.setdefault(var, "1")
    from ..closedloop.camera import LoopOptions, run_closed_loop

    sc = Scenario.from_dict(tomllib.loads(scenario_toml), origin="camera-rate study")
    est = None
    opts = LoopOptions(detector=mode.detector, camera_rate_hz=rate, loop=mode.loop, latency_ms=mode.latency_ms,
                       seed=seed, models_dir=models_dir, threads=1)
    if mode.detector in ("yolo", "rtdetr", "hybrid", "oracle"):
        from .sweep_spec import estimator_fingerprint

        eca = opts.eca_choice  # the hybrid's ECA as the loop would pick it (tracked in the robust loop)
        # keyed on the files' content too: a model retrained (or calibrated again) in this process is loaded again
        key = (mode.detector, models_dir, eca, estimator_fingerprint(mode.detector, models_dir, eca))
        if key not in _EST_CACHE:
            from ..perception import load_estimator

            _EST_CACHE[key] = load_estimator(mode.detector, models_dir=models_dir, threads=1,
                                             map_size_px=(sc.map.width, sc.map.height), eca_path=eca)
        est = _EST_CACHE[key]
    t0, c0 = time.perf_counter(), time.process_time()
    s = run_closed_loop(sc, options=opts, start_px=tuple(start), t_final=t_final, lost_px=lost_px,
                        estimator=est).summary()
    return {"reached": bool(s["reached"]), "collided": bool(s["collided"]), "lost": bool(s.get("lost")),
            "time_to_source_s": s["time_to_source_s"], "frames": int(s.get("frames", 0)),
            "mean_latency_ms": float(s.get("mean_latency_ms", 0.0)), "wall_s": time.perf_counter() - t0,
            "cpu_s": time.process_time() - c0}


def camera_rate_study(*, scenario: Scenario | None = None, modes: Sequence[RateMode] | None = None,
                      ladder: Sequence[float] = DEFAULT_LADDER, starts=DEFAULT_STARTS, t_final: float = 60.0,
                      seed: int = 0, models_dir: str | None = None, workers: int | None = None,
                      full_grid: Callable[[RateMode], bool] = lambda m: m.detector == "noisy",
                      lost_px: float = 10.0, fail_fast: bool = True, cache: str | Path | None = None,
                      log: Callable[[str], None] | None = None) -> list[ModeThreshold]:
    """Run the study; one :class:`ModeThreshold` per mode. ``workers``: processes (default: one per
    core, 1 = in this process). ``fail_fast`` applies to the bisected (not ``full_grid``) modes."""
    sc = scenario or paper_scenario()
    modes = list(modes if modes is not None else default_modes())
    ladder = sorted(float(r) for r in ladder)
    if not ladder or any(not (math.isfinite(r) and r > 0) for r in ladder):
        raise ValueError(f"ladder must be rates > 0 Hz, got {ladder!r}")
    for i, p in enumerate(starts):
        sc.validate_start(p, f"starts[{i}]")
    toml = sc.to_toml()
    searches = [_Search(ladder, full_grid(m)) for m in modes]
    results = [ModeThreshold(m) for m in modes]
    settings = {"scenario": toml, "starts": [list(map(float, st)) for st in starts], "t_final": float(t_final),
                "seed": int(seed), "models_dir": models_dir, "lost_px": float(lost_px)}
    from .reproduce import loop_job_models

    # the fingerprint of the model files each mode loads (None: the noisy oracle): part of a cached rung's key
    fingerprints = [loop_job_models(m.detector, m.loop, (), models_dir) for m in modes]
    cached: dict = {}
    other_models: set = set()  # (mode, rate) cached for other model files only (or by a study before fingerprints)
    if cache is not None:
        cache = Path(cache)
        if cache.is_file():
            for line in cache.read_text(encoding="utf-8").splitlines():
                try:
                    rec = json.loads(line)
                except ValueError:
                    continue  # a line cut short by an interruption
                if rec.get("settings") == settings:
                    key = (json.dumps(rec["mode"], sort_keys=True), float(rec["rate_hz"]))
                    cached[(*key, rec.get("models"))] = rec["point"]
                    other_models.add(key)

    def cache_key(mi, i):
        return (json.dumps(asdict(modes[mi]), sort_keys=True), float(ladder[i]), fingerprints[mi])
    n_workers = workers or os.cpu_count() or 1
    args = dict(scenario_toml=toml, t_final=float(t_final), seed=int(seed), models_dir=models_dir,
                lost_px=float(lost_px))

    def point(rate, outs, wall) -> RatePoint:  # outs: the runs that ran (fail-fast may cancel the rest)
        times = [o["time_to_source_s"] for o in outs if o["reached"]]
        return RatePoint(rate_hz=rate, n_starts=len(outs), reached=sum(o["reached"] for o in outs),
                         collided=sum(o["collided"] for o in outs), lost=sum(o["lost"] for o in outs),
                         worst_time_s=max(times) if times else None, frames=sum(o["frames"] for o in outs),
                         mean_latency_ms=sum(o["mean_latency_ms"] for o in outs) / max(1, len(outs)), wall_s=wall,
                         cpu_s=sum(o["cpu_s"] for o in outs))

    def finish(mi, i, outs, wall, pt=None):
        pt = pt or point(ladder[i], [o for o in outs if o is not None], wall)
        if cache is not None and outs is not None:  # computed here (not taken from the cache): the last line wins
            with open(cache, "a", encoding="utf-8") as fh:  # one line per rung, appended when it completes
                fh.write(json.dumps({"settings": settings, "mode": asdict(modes[mi]), "rate_hz": ladder[i],
                                     "models": fingerprints[mi], "point": asdict(pt)}) + "\n")
        results[mi].points.append(pt)
        searches[mi].record(i, pt.success)
        if log:
            log(f"{modes[mi].name} @ {ladder[i]:g} Hz: {pt.reached}/{pt.n_starts} reached, {pt.collided} collided, "
                f"{pt.lost} lost ({wall:.1f} s)")

    def from_cache(mi, i) -> bool:
        key = cache_key(mi, i)
        got = cached.get(key)
        if got is None and key[:2] in other_models and log:
            log(f"{modes[mi].name} @ {ladder[i]:g} Hz: the cache holds this rung for other model files (retrained "
                f"or replaced since, or cached before the cache recorded them): computed again")
        # a rung that fail-fast stopped early ran only some of the starts: it stands for the rung only in a study
        # that would stop there too, not in one that runs every start (fail_fast=False, or a full-grid mode)
        if got is None or (got["n_starts"] < len(starts) and not (fail_fast and not searches[mi].full)):
            return False
        finish(mi, i, None, got["wall_s"], pt=RatePoint(**got))
        return True

    if n_workers == 1:
        for mi, srch in enumerate(searches):
            while (i := srch.next_index()) is not None:
                if from_cache(mi, i):
                    continue
                t0 = time.perf_counter()
                outs = []
                for st in starts:
                    outs.append(_run_task(modes[mi], ladder[i], st, **args))
                    o = outs[-1]
                    if fail_fast and not srch.full and not (o["reached"] and not o["collided"]):
                        break
                finish(mi, i, outs, time.perf_counter() - t0)
    else:
        import multiprocessing as mp

        ctx = mp.get_context("spawn")
        with ProcessPoolExecutor(max_workers=n_workers, mp_context=ctx) as ex:
            pending: dict = {}  # future -> (mode index, rung)
            batches: dict = {}  # (mode index, rung) -> [outs], start time

            def submit(mi):
                i = searches[mi].next_index()
                while i is not None and from_cache(mi, i):
                    i = searches[mi].next_index()
                if i is None:
                    return
                batches[(mi, i)] = ([None] * len(starts), time.perf_counter())
                for k, st in enumerate(starts):
                    f = ex.submit(_run_task, modes[mi], ladder[i], tuple(st), **args)
                    pending[f] = (mi, i, k)

            for mi in range(len(modes)):
                submit(mi)
            while pending:
                done, _ = wait(list(pending), return_when=FIRST_COMPLETED)
                for f in done:
                    mi, i, k = pending.pop(f)
                    if f.cancelled():
                        continue
                    outs, t0 = batches[(mi, i)]
                    o = outs[k] = f.result()
                    failed = not (o["reached"] and not o["collided"])
                    if fail_fast and failed and not searches[mi].full:
                        for g, key in list(pending.items()):  # the rung fails: drop its runs not yet started
                            if key[:2] == (mi, i) and g.cancel():
                                del pending[g]
                    if not any(key[:2] == (mi, i) for key in pending.values()):
                        del batches[(mi, i)]
                        finish(mi, i, outs, time.perf_counter() - t0)
                        submit(mi)
    for res, srch in zip(results, searches):
        res.threshold_hz, res.at_or_below, res.monotone = srch.threshold()
        res.points.sort(key=lambda p: p.rate_hz)
    return results


def rate_table_markdown(results: Sequence[ModeThreshold]) -> str:
    """Markdown: one row per mode, its threshold and the evaluated rates (reached / starts)."""
    lines = ["| loop | position source | latency | threshold rate | evaluated: rate (reached/starts, lost) |",
             "|---|---|---|---|---|"]
    for r in results:
        m = r.mode
        if r.threshold_hz is None:
            thr = f"fails at every rate tried (up to {max(p.rate_hz for p in r.points):g} Hz)" if r.points else "-"
        elif r.at_or_below:
            thr = f"<= {r.threshold_hz:g} Hz"
        else:
            thr = f"{r.threshold_hz:g} Hz"
        if not r.monotone:
            thr += " (not monotone)"
        lat = "measured" if m.latency_ms == "measured" else f"{m.latency_ms:g} ms (paper)"
        if m.latency_ms == "measured" and r.points:
            lat += f", {sum(p.mean_latency_ms for p in r.points) / len(r.points):.1f} ms"
        pts = ", ".join(f"{p.rate_hz:g} Hz ({p.reached}/{p.n_starts}{f', {p.lost} lost' if p.lost else ''})"
                        for p in r.points)
        lines.append(f"| {m.loop} | {LABELS.get(m.detector, m.detector)} | {lat} | {thr} | {pts} |")
    return "\n".join(lines)


def plot_success_vs_rate(results: Sequence[ModeThreshold], path: str | Path) -> Path:
    """The figure: success rate (share of the starts that ran which reached with no collision) against
    camera rate, one line per mode (solid: paper loop, dashed: robust loop; offset by up to +-0.03)."""
    from ..io import atomic_save_figure, new_figure

    fig = new_figure((8.5, 4.8))  # a bare figure: writing it touches no matplotlib backend
    ax = fig.subplots()
    colours = {"noisy": "0.3", "yolo": "tab:blue", "rtdetr": "tab:red", "hybrid": "tab:green"}
    n = len(results)
    for idx, r in enumerate(results):
        if not r.points:
            continue
        xs = [p.rate_hz for p in r.points]
        # a run stops at its first entry into the source disc or into the obstacle, so "reached" runs did not
        # collide; lines are offset by up to +-0.03 so that equal curves do not hide each other
        off = 0.06 * (idx / max(1, n - 1) - 0.5)
        ys = [p.reached / p.n_starts + off for p in r.points]
        ls = "-" if r.mode.loop == "paper" else "--"
        mk = "o" if r.mode.latency_ms == "measured" else "s"
        ax.plot(xs, ys, ls=ls, marker=mk, ms=4, color=colours.get(r.mode.detector, "k"), label=r.mode.name)
    ax.set_xscale("log")
    ax.set_xlabel("camera rate (Hz)")
    ax.set_ylabel("success rate (starts reached, no collision)")
    ax.set_ylim(-0.05, 1.05)
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=6.5, loc="center left", bbox_to_anchor=(1.0, 0.5))
    ax.set_title("Camera rate: solid = paper loop (eq. 12), dashed = robust loop (lines offset by up to 0.03)",
                 fontsize=9)
    fig.tight_layout()
    return atomic_save_figure(fig, Path(path), dpi=120)
