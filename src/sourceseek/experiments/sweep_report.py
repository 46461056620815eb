"""``sourceseek sweep-report DIR``: safety and success rates of a sweep, with exact intervals.

From ``DIR/runs.parquet`` (written by ``sourceseek sweep``) it writes ``DIR/report/report.md``
and a self-contained ``report.html`` (figures embedded) plus ``summary.json``:

- per group (every combination of the sweep's categorical axes, e.g. detector x occlusion x
  loop preset) and per axis on its own: runs, reach rate and collision rate, each with the exact
  **Clopper-Pearson** 95 % interval (two-sided, ``scipy.stats.binomtest(...).proportion_ci``),
  and the **one-sided 95 % upper bound** of the collision rate (the figure to cite as "at most":
  0 collisions in 1,200 runs gives at most 0.25 %); time to source (median, p95) and minimum
  clearance (min, p5);
- distributions of time to source and of the minimum clearance per group;
- a map of the starts coloured by outcome (reached, timeout, collided, error), over the base
  scene (random scenes: each start is drawn relative to its own scene, so the map marks them
  only, without one obstacle);
- under camera-condition schedules, per segment of each schedule (:func:`segment_stats`): the runs
  that spent time in it, its frames, the gated share, the pooled perception RMSE, and the outcomes of
  the runs that ended in it.

Rates are over the rows with ``status == "ok"``; runs that raised are counted separately.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from ..io import atomic_save_figure, atomic_write_json, new_figure, read_json_or_none
from .report import Report

__all__ = ["clopper_pearson", "upper_bound_one_sided", "load_rows", "group_stats", "sweep_report",
           "categorical_axes"]

_NOT_GROUPED = ("axis.start_x_px", "axis.start_y_px", "axis.scene", "axis.seed")
MAX_LEVELS = 12


def clopper_pearson(k: int, n: int, confidence: float = 0.95) -> tuple[float, float]:
    """Exact two-sided Clopper-Pearson interval for k successes in n trials (NaN, NaN for n = 0)."""
    if n <= 0:
        return (math.nan, math.nan)
    from scipy.stats import binomtest

    ci = binomtest(int(k), int(n)).proportion_ci(confidence_level=confidence, method="exact")
    return float(ci.low), float(ci.high)


def upper_bound_one_sided(k: int, n: int, confidence: float = 0.95) -> float:
    """Exact one-sided upper bound: the largest p with P(X <= k | n, p) >= 1 - confidence."""
    if n <= 0:
        return math.nan
    if k >= n:
        return 1.0
    from scipy.stats import beta

    return float(beta.ppf(confidence, k + 1, n - k))


def load_rows(folder: str | Path) -> list[dict]:
    """The sweep's rows (``runs.parquet``)."""
    import pyarrow.parquet as pq

    path = Path(folder) / "runs.parquet"
    if not path.is_file():
        from .sweep_spec import SweepSpecError

        raise SweepSpecError("DIR", f"{path} not found", "run `sourceseek sweep ... --out DIR` first")
    return pq.read_table(path).to_pylist()


def categorical_axes(rows: Sequence[dict]) -> list[str]:
    """Axis columns to group by: the swept ones with 2..12 distinct values (starts, scenes, seeds not)."""
    cols = sorted({k for r in rows for k in r if k.startswith("axis.") and k not in _NOT_GROUPED})
    out = []
    for c in cols:
        levels = {json.dumps(r.get(c), default=str) for r in rows}
        if 2 <= len(levels) <= MAX_LEVELS:
            out.append(c)
    return out


def _outcome(r: dict) -> str:
    if r.get("status") != "ok":
        return "error"
    if r.get("collided"):
        return "collided"
    if r.get("reached"):
        return "reached"
    return "not reached"


def group_stats(rows: Sequence[dict]) -> dict[str, Any]:
    """Counts, rates with Clopper-Pearson intervals, time-to-source and clearance statistics."""
    ok = [r for r in rows if r.get("status") == "ok"]
    n = len(ok)
    reached = sum(bool(r.get("reached")) for r in ok)
    collided = sum(bool(r.get("collided")) for r in ok)
    tts = np.array([r["time_to_source_s"] for r in ok if r.get("reached") and r.get("time_to_source_s") is not None],
                   dtype=float)
    clr = np.array([r["min_clearance_px"] for r in ok if r.get("min_clearance_px") is not None], dtype=float)
    left = sum(bool(r.get("left_map")) for r in ok)
    rmse = np.array([r["perception_rmse_px"] for r in ok if r.get("perception_rmse_px") is not None], dtype=float)
    return {
        "runs": len(rows), "ok": n, "errors": len(rows) - n,
        "reached": reached, "reach_rate": reached / n if n else math.nan,
        "reach_ci95": clopper_pearson(reached, n),
        "collided": collided, "collision_rate": collided / n if n else math.nan,
        "collision_ci95": clopper_pearson(collided, n),
        "collision_upper95_one_sided": upper_bound_one_sided(collided, n),
        "time_to_source_median_s": float(np.median(tts)) if tts.size else None,
        "time_to_source_p95_s": float(np.percentile(tts, 95)) if tts.size else None,
        "min_clearance_min_px": float(clr.min()) if clr.size else None,
        "min_clearance_p5_px": float(np.percentile(clr, 5)) if clr.size else None,
        "left_map": left,
        "perception_rmse_median_px": float(np.median(rmse)) if rmse.size else None,
    }


def _groups(rows: Sequence[dict], keys: Sequence[str]) -> dict[tuple, list[dict]]:
    out: dict[tuple, list[dict]] = {}
    for r in rows:
        out.setdefault(tuple(r.get(k) for k in keys), []).append(r)
    return dict(sorted(out.items(), key=lambda kv: json.dumps(kv[0], default=str)))


def _pct(x: float | None) -> str:
    return "–" if x is None or (isinstance(x, float) and math.isnan(x)) else f"{100 * x:.2f} %"


def _ci(ci) -> str:
    lo, hi = ci
    return "–" if math.isnan(lo) else f"[{100 * lo:.2f}, {100 * hi:.2f}] %"


def _termination(r: dict) -> str:
    """How a run ended: its termination, or for a run that raised the first line of its error (80 characters)."""
    if r.get("status") != "ok":
        return ((r.get("error") or "error").strip().splitlines() or ["error"])[0][:80]
    return r.get("termination") or ""


def _label(value) -> str:
    """A group's axis value in a table: yes / no for a bool (as the table of runs that did not reach writes it), else
    as written (str: distinct levels stay distinct, 1.0005 and 1.001 too)."""
    return ("yes" if value else "no") if isinstance(value, bool) else str(value)


def _count(n, noun: str) -> str:
    """``n noun``, the noun singular for 1 (1 worker, 2 workers; a missing count is written as it is)."""
    return f"{n} {noun}" if n == 1 else f"{n} {noun}s"


def _num(x, nd=2) -> str:
    return "–" if x is None else f"{x:.{nd}f}"


def _stat_row(label: Sequence[str], s: dict) -> list:
    return [*label, s["ok"], f"{s['reached']} ({_pct(s['reach_rate'])})", _ci(s["reach_ci95"]),
            f"{s['collided']} ({_pct(s['collision_rate'])})", _ci(s["collision_ci95"]),
            _pct(s["collision_upper95_one_sided"]), _num(s["time_to_source_median_s"]),
            _num(s["time_to_source_p95_s"]), _num(s["min_clearance_min_px"]), s["errors"]]


_HEADER = ["runs", "reached", "reach 95 % CI", "collided", "collision 95 % CI", "collision ≤ (95 %, one-sided)",
           "time to source median (s)", "p95 (s)", "min clearance (px)", "errors"]


def _short(c: str) -> str:
    return c[len("axis."):] if c.startswith("axis.") else c


def _fig_distributions(rows, keys, path: Path) -> Path:
    groups = _groups(rows, keys) if keys else {("all",): list(rows)}
    fig = new_figure((11, 3.8))
    axes = fig.subplots(1, 2)
    for label, rs in groups.items():
        name = ", ".join(f"{_short(k)}={v}" for k, v in zip(keys, label)) if keys else "all runs"
        ok = [r for r in rs if r.get("status") == "ok"]
        t = [r["time_to_source_s"] for r in ok if r.get("reached") and r.get("time_to_source_s") is not None]
        c = [r["min_clearance_px"] for r in ok if r.get("min_clearance_px") is not None]
        if t:
            axes[0].hist(t, bins=30, histtype="step", lw=1.3, label=name)
        if c:
            axes[1].hist(c, bins=30, histtype="step", lw=1.3, label=name)
    axes[0].set_xlabel("time to source (s), reached runs")
    axes[1].set_xlabel("minimum clearance to the obstacle edge (px)")
    axes[1].axvline(0, color="r", lw=0.8)
    for ax in axes:
        ax.set_ylabel("runs")
        if ax.get_legend_handles_labels()[0]:
            ax.legend(fontsize=7)
    fig.tight_layout()
    return atomic_save_figure(fig, path)


def _fig_starts(rows, path: Path) -> Path:
    from matplotlib.patches import Circle, Polygon

    from ..world.scenario import diamond_vertices_px

    ax = new_figure((8, 5)).subplots()
    fig = ax.figure
    r0 = rows[0]
    W, H = r0.get("scenario.map.width", 100.0), r0.get("scenario.map.height", 60.0)
    prefixes = ["scenario.obstacle."] if "scenario.obstacle.center_x" in r0 else sorted(
        {k[:k.index(".center_x") + 1] for k in r0 if k.startswith("scenario.obstacle.") and k.endswith(".center_x")})

    def obstacles(r):  # ((x, y, radius), ...) of one row: one [obstacle] table or several [[obstacle]] tables
        return tuple((r.get(p + "center_x"), r.get(p + "center_y"), r.get(p + "radius")) for p in prefixes)

    scenes = {(obstacles(r), r.get("scenario.source.center_x"), r.get("scenario.source.center_y")) for r in rows}
    if len(scenes) == 1:  # one scene: draw it
        sx, sy, srad = (r0.get("scenario.source.center_x"), r0.get("scenario.source.center_y"),
                        r0.get("scenario.source.radius"))
        margin = r0.get("scenario.controller.covering_margin_px", 0.0) or 0.0
        drawn = [(ox, oy, orad) for ox, oy, orad in obstacles(r0) if None not in (ox, oy, orad)]
        for ox, oy, orad in drawn:
            ax.add_patch(Circle((ox, oy), orad, color="0.3", zorder=1))
            ax.add_patch(Polygon(diamond_vertices_px((ox, oy), orad * math.sqrt(2) + margin), closed=True,
                                 fill=False, ls="--", ec="k", lw=0.8))
        unknown = [] if drawn else ["obstacle"]
        if None in (sx, sy, srad):  # rows without the scene's columns (a hand-made runs.parquet): not drawn
            unknown.insert(0, "source")
        else:
            ax.add_patch(Circle((sx, sy), srad, color="gold", alpha=0.5, zorder=1))
        title = "starts coloured by outcome" + (f" ({' and '.join(unknown)} not in runs.parquet: not drawn)"
                                                if unknown else "")
    else:
        title = f"starts coloured by outcome ({len(scenes)} random scenes: obstacles not drawn)"
    colours = {"reached": "tab:green", "not reached": "tab:orange", "collided": "tab:red", "error": "k"}
    for outcome, col in colours.items():
        pts = [(r["start_x_px"], r["start_y_px"]) for r in rows if _outcome(r) == outcome]
        if pts:
            P = np.asarray(pts)
            ax.scatter(P[:, 0], P[:, 1], s=10 if outcome == "reached" else 26, c=col,
                       marker="o" if outcome == "reached" else "x", label=f"{outcome} ({len(pts)})", zorder=3)
    ax.set_xlim(0, W)
    ax.set_ylim(H, 0)
    ax.set_aspect("equal")
    ax.set_xlabel("x (px)")
    ax.set_ylabel("y (px, down)")
    ax.set_title(title, fontsize=9)
    ax.legend(fontsize=7, loc="lower left")
    fig.tight_layout()
    return atomic_save_figure(fig, path)


def sweep_report(folder: str | Path, *, out: str | Path | None = None) -> tuple[Path, Path]:
    """Write the report of the sweep in ``folder`` (to ``folder/report`` by default)."""
    folder = Path(folder)
    rows = load_rows(folder)
    if not rows:
        from .sweep_spec import SweepSpecError

        raise SweepSpecError("DIR", f"{folder}/runs.parquet has no rows", "run the sweep (or let it finish) first")
    dest = Path(out) if out is not None else folder / "report"
    dest.mkdir(parents=True, exist_ok=True)
    meta = read_json_or_none(folder / "sweep.json") or {}
    keys = categorical_axes(rows)
    total = group_stats(rows)
    rep = Report(f"Sweep report: {meta.get('name', folder.name)}")
    rep.paragraph(f"{len(rows)} runs from {folder}/runs.parquet ({meta.get('planned', '?')} planned, "
                  f"{meta.get('missing', 0)} missing, {total['errors']} raised an error). "
                  f"Intervals: exact Clopper-Pearson, 95 % two-sided; '≤' is the exact one-sided 95 % upper bound. "
                  f"Rates over the {total['ok']} runs that completed.")
    if meta.get("runs_per_hour"):
        rep.paragraph(f"Throughput of the last invocation: {meta['runs_per_hour']:.0f} runs/hour "
                      f"({_count(meta.get('computed_now'), 'run')} in {meta.get('compute_wall_s', 0):.0f} s, "
                      f"{_count(meta.get('workers'), 'worker')}, scheduler {meta.get('scheduler')}).")
    if meta.get("scene_redraws_total"):
        rep.paragraph(f"Random scenes: {meta['scene_redraws_total']} invalid draws were rejected by the scenario "
                      f"checks and redrawn.")
    rep.heading("All runs")
    rep.table(["group", *_HEADER], [_stat_row(["all"], total)])
    summary: dict[str, Any] = {"all": total, "by_axis": {}, "groups": []}
    for k in keys:
        rows_k = [_stat_row([_label(v[0])], group_stats(rs)) for v, rs in _groups(rows, [k]).items()]
        rep.heading(f"Per {_short(k)}")
        rep.table([_short(k), *_HEADER], rows_k)
        summary["by_axis"][k] = {json.dumps(v[0], default=str): group_stats(rs) for v, rs in _groups(rows, [k]).items()}
    g_key = "scene.guarantee_met"
    if any(r.get(g_key) is not None for r in rows):
        by_g = {v[0]: rs for v, rs in _groups([r for r in rows if r.get(g_key) is not None], [g_key]).items()}
        rep.heading("Per the controller's guarantee conditions")
        rep.paragraph("Whether the run's scene meets the conditions of the hybrid controller's guarantees "
                      "(Scenario.guarantee_report: the source centre inside O_1 ∩ O_2 of every obstacle's covering, "
                      "and no barrier acting at the source). The scenario checks report these but do not enforce "
                      "them; outcomes outside them are measured, not covered by the theory.")
        rep.table(["conditions met", *_HEADER],
                  [_stat_row(["yes" if v else "no"], group_stats(rs)) for v, rs in sorted(by_g.items(),
                                                                                         key=lambda kv: not kv[0])])
        summary["by_guarantee"] = {("met" if v else "not_met"): group_stats(rs) for v, rs in by_g.items()}
    if any(r.get("segment_at_end") is not None for r in rows):
        _segment_section(rep, rows, summary, keys)
    if len(keys) >= 2:
        rep.heading("Per group (all combinations)")
        g_rows = []
        for label, rs in _groups(rows, keys).items():
            s = group_stats(rs)
            g_rows.append(_stat_row([_label(v) for v in label], s))
            summary["groups"].append({"group": dict(zip(keys, label)), **s})
        rep.table([*[_short(k) for k in keys], *_HEADER], g_rows)
    fig_keys = keys[:1] if keys else []
    _fig_distributions(rows, fig_keys, dest / "distributions.png")
    rep.heading("Distributions")
    rep.figure("distributions.png", "time to source (reached runs) and minimum clearance"
               + (f", per {_short(fig_keys[0])}" if fig_keys else ""))
    _fig_starts(rows, dest / "starts.png")
    rep.heading("Starts by outcome")
    rep.figure("starts.png", "each run's start, coloured by outcome (collided and not-reached marked x)")
    fails = [r for r in rows if _outcome(r) != "reached"][:30]
    if fails:
        rep.heading("Runs that did not reach (first 30)")
        rep.table(["run_id", "outcome", "start (px)", "termination", "min clearance (px)", "guarantee conditions met",
                   *[_short(k) for k in keys]],
                  [[r["run_id"], _outcome(r), f"({r['start_x_px']:.2f}, {r['start_y_px']:.2f})",
                    _termination(r), _num(r.get("min_clearance_px")),
                    {True: "yes", False: "no"}.get(r.get("scene.guarantee_met"), "–"),
                    *[r.get(k) for k in keys]] for r in fails])
    md, page = rep.write(dest)
    atomic_write_json(dest / "summary.json", summary)
    return md, page


def segment_stats(rows: Sequence[dict], by: Sequence[str] = ()) -> list[dict[str, Any]]:
    """Per (values of the ``by`` columns, camera schedule, segment) over the runs of a sweep under camera-condition
    schedules (the rows' ``segment.I.*`` columns, :func:`~sourceseek.experiments.sweep_rows.segment_columns`): the
    runs that spent time in it, its frames, those without an estimate, the share gated, the perception RMSE pooled
    over its frames with an estimate, and the outcomes of the runs that ended in it. ``by``: e.g. the sweep's other
    categorical axes (``axis.detector``), so that runs of different detectors are not pooled."""
    out: dict[tuple, dict[str, Any]] = {}
    for r in rows:
        sched = r.get("camera_schedule")
        if r.get("status") != "ok" or sched is None:
            continue
        group = tuple(json.dumps(r.get(k), default=str) for k in by)
        i = 0
        while f"segment.{i}.frames" in r and r[f"segment.{i}.frames"] is not None:
            d = out.setdefault((group, sched, i), {"group": {k: r.get(k) for k in by},
                                                   "camera_schedule": sched, "schedule": _schedule_label(r),
                                            "segment": i, "start_s": r[f"segment.{i}.start_s"],
                                            "text": r[f"segment.{i}.text"], "runs_in_segment": 0, "frames": 0,
                                            "frames_without_estimate": 0, "gated_frames": 0, "_sq": 0.0, "_n": 0, "ended_here": 0,
                                            "reached_here": 0, "collided_here": 0})
            frames = int(r[f"segment.{i}.frames"])
            d["runs_in_segment"] += int((r.get(f"segment.{i}.time_in_segment_s") or 0.0) > 0.0)
            d["frames"] += frames
            d["gated_frames"] += int(r.get(f"segment.{i}.gated_frames") or 0)
            missed = int(r.get(f"segment.{i}.frames_without_estimate") or 0)
            d["frames_without_estimate"] += missed
            rmse, n = r.get(f"segment.{i}.perception_rmse_px"), frames - missed
            if rmse is not None and n > 0:
                d["_sq"] += float(rmse) ** 2 * n
                d["_n"] += n
            if r.get("segment_at_end") == i:
                d["ended_here"] += 1
                d["reached_here"] += int(bool(r.get("reached")))
                d["collided_here"] += int(bool(r.get("collided")))
            i += 1
    stats = []
    for key in sorted(out):
        d = out[key]
        sq, n = d.pop("_sq"), d.pop("_n")
        d["gated_share"] = d["gated_frames"] / d["frames"] if d["frames"] else None
        d["perception_rmse_px"] = math.sqrt(sq / n) if n else None
        d["collision_upper95_one_sided"] = upper_bound_one_sided(d["collided_here"], d["ended_here"]) \
            if d["ended_here"] else None
        stats.append(d)
    return stats


def _schedule_label(row: dict) -> str:
    """A row's schedule by its segments' names (``clean;1s=harsh;2s=clean``; the canonical text, which groups the
    rows, spells every camera out)."""
    parts, i = [], 0
    while f"segment.{i}.text" in row and row[f"segment.{i}.text"] is not None:
        t = row[f"segment.{i}.text"]
        parts.append(t if i == 0 else f"{float(row[f'segment.{i}.start_s']):g}s={t}")
        i += 1
    return ";".join(parts)


def _segment_section(rep: Report, rows: Sequence[dict], summary: dict[str, Any], keys: Sequence[str]) -> None:
    by = [k for k in keys if k not in ("axis.degrade", "axis.degrade.schedule")]  # the schedule is a key already
    stats = segment_stats(rows, by)
    rep.heading("Per camera segment")
    rep.paragraph("Runs under a camera-condition schedule: per segment of each schedule"
                  + (f" and each {', '.join(_short(k) for k in by)}" if by else "")
                  + ", the runs that spent time in it, its frames over those runs, those that gave no estimate, the "
                  "share the loop's gate rejected, the perception RMSE pooled over its frames with an estimate, and the "
                  "runs that ended in it (reached the source, collided, or ran out of time while that segment was "
                  "active).")

    def first(j, d):  # a group's and a schedule's name on its first row only
        return j == 0 or (stats[j - 1]["group"], stats[j - 1]["camera_schedule"]) != (d["group"], d["camera_schedule"])

    rep.table([*[_short(k) for k in by], "schedule", "segment", "from (s)", "camera", "runs in it", "frames",
               "no estimate", "gated", "RMSE (px)", "ended in it", "reached", "collided (≤)"],
              [[*[str(d["group"][k]) if first(j, d) else "" for k in by], d["schedule"] if first(j, d) else "",
                str(d["segment"]), _num(d["start_s"]), d["text"], str(d["runs_in_segment"]), str(d["frames"]),
                str(d["frames_without_estimate"]), _pct(d["gated_share"]), _num(d["perception_rmse_px"], 3),
                str(d["ended_here"]), str(d["reached_here"]),
                f"{d['collided_here']} (≤ {_pct(d['collision_upper95_one_sided'])})"]
               for j, d in enumerate(stats)])
    summary["by_camera_segment"] = stats


def headline_rows(folder: str | Path) -> list[list]:
    """One summary row per sweep folder under ``folder`` (each with a runs.parquet): for reproduce's report.
    Where two or more sweeps ran the same loop preset, a pooled row per preset follows ("all N sweeps,
    LOOP loop"): the collision bound over every run of that loop together (0 of 1,200 gives at most 0.25 %)."""
    out = []
    folder = Path(folder)
    pooled: dict[str, tuple[list[str], list[dict]]] = {}
    for sub in sorted(p for p in folder.iterdir() if (p / "runs.parquet").is_file()) if folder.is_dir() else []:
        rows = load_rows(sub)
        meta = read_json_or_none(sub / "sweep.json") or {}
        name = meta.get("name", sub.name)
        out.append(_headline_row(name, f"{group_stats(rows)['ok']} of {meta.get('planned', '?')}", rows))
        for r in rows:
            names, acc = pooled.setdefault(_loop_preset(r), ([], []))
            if not names or names[-1] != name:
                names.append(name)
            acc.append(r)
    for preset, (names, rows) in sorted(pooled.items()):
        if len(names) > 1:
            out.append(_headline_row(f"all {len(names)} sweeps, {preset} loop (pooled: {', '.join(names)})",
                                     f"{group_stats(rows)['ok']}", rows))
    return out


def _loop_preset(row: dict) -> str:
    """The loop preset a row ran under: the run's effective loop ("loop.preset" of its summary), else the one
    its options name (a preset name, or a loop table with a preset)."""
    for key in ("loop.preset", "measurement.loop.preset", "options.loop.preset", "options.loop"):
        v = row.get(key)
        if isinstance(v, str) and v:
            return v
    return "unknown"


def _headline_row(name: str, done: str, rows: Sequence[dict]) -> list:
    s = group_stats(rows)
    return [name, done, f"{s['reached']} ({_pct(s['reach_rate'])}) {_ci(s['reach_ci95'])}",
            f"{s['collided']} ({_pct(s['collision_rate'])})", _pct(s["collision_upper95_one_sided"]),
            _num(s["time_to_source_median_s"]), _num(s["time_to_source_p95_s"]),
            _num(s["min_clearance_min_px"]), s["errors"]]


HEADLINE_HEADER = ["sweep", "runs done", "reached (95 % CI)", "collided", "collision ≤ (95 %, one-sided)",
                   "time to source median (s)", "p95 (s)", "min clearance (px)", "errors"]
