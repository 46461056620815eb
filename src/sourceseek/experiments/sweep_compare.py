"""``sourceseek sweep-compare A B``: two sweeps of the same runs, compared run for run.

Two sweeps that draw the same runs (the same seed and axes: the same starts, scenes and backgrounds) and differ in a
setting (a loop option, the ECA, a detector) are **paired**: each run of A has its twin in B, matched on every axis
column the two sweeps share (``axis.*``: start, scene, seed, background, ...). Comparing their reach rates as two
independent samples throws that pairing away; this report keeps it:

- **reach**: pairs where only A reached ("A won") against pairs where only B reached ("B won"), with the exact
  two-sided **McNemar** test (a binomial test of the discordant pairs at 1/2, ``scipy.stats.binomtest``); the same
  for collisions;
- **time to the source** over the pairs where both reached: how many A was faster / slower in, the median of
  ``t_B - t_A`` (s), and the two-sided **Wilcoxon signed-rank** test of those differences
  (``scipy.stats.wilcoxon``, ties left out);
- **perception cost**: the median over runs of each run's ``mean_ms_per_frame`` (wall-clock ms, so compare it only
  between sweeps run on the same machine at a similar load; in the fast loop a run's figure is its lockstep batch's
  average, which may mix groups such as backgrounds) and the median per-pair ratio B / A;

overall and per group of the shared categorical axes (as ``sweep-report`` groups). The settings that differ
between the two sweeps (their ``options.*`` and ``scenario.*`` columns) are listed at the top, so the report says
what was compared. Only pairs whose two runs completed (``status == "ok"``) count; the rest are reported.

Writes ``report.md``, a self-contained ``report.html`` and ``summary.json`` (default folder: ``A/compare-<B's
folder name>``).
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from ..io import atomic_write_json
from .report import Report
from .sweep_report import _NOT_GROUPED, MAX_LEVELS, _groups, _label, _short, load_rows

__all__ = ["paired_stats", "pair_runs", "sweep_compare"]

_SETTING_PREFIXES = ("options.", "scenario.")


def _err(field: str, problem: str, fix: str):
    from .sweep_spec import SweepSpecError

    return SweepSpecError(field, problem, fix)


def _key_value(v: Any) -> str:
    return json.dumps(v, sort_keys=True, default=str)


def pair_runs(rows_a: Sequence[dict], rows_b: Sequence[dict]) -> tuple[list[str], list[tuple[dict, dict]], int, int]:
    """Match the runs of two sweeps on their shared ``axis.*`` columns: ``(keys, pairs, unpaired_a, unpaired_b)``.

    Raises a :class:`~sourceseek.experiments.sweep_spec.SweepSpecError` when the sweeps share no axis, when two
    runs of one sweep have the same axis values (they cannot be told apart), or when no run of A has a twin in B.
    """
    cols_a = {k for r in rows_a for k in r if k.startswith("axis.")}
    cols_b = {k for r in rows_b for k in r if k.startswith("axis.")}
    keys = sorted(cols_a & cols_b)
    if not keys:
        raise _err("B", "the two sweeps share no axis to pair their runs on",
                   "compare two sweeps with the same axes (the same spec with one option changed and the same seed)")
    index: list[dict[tuple, dict]] = []
    for name, rows in (("A", rows_a), ("B", rows_b)):
        seen: dict[tuple, dict] = {}
        for r in rows:
            k = tuple(_key_value(r.get(c)) for c in keys)
            if k in seen:
                extra = sorted((cols_a | cols_b) - set(keys))
                raise _err(name, f"two runs of sweep {name} have the same values of the shared axes "
                                 f"({', '.join(_short(c) for c in keys)}): {dict(zip(keys, k))}",
                           "compare sweeps whose runs differ only in settings that are constant in each sweep"
                           + (f"; axes that only one sweep has: {', '.join(_short(c) for c in extra)}" if extra else ""))
            seen[k] = r
        index.append(seen)
    both = [k for k in index[0] if k in index[1]]
    if not both:
        raise _err("B", "no run of A has a twin in B (no shared values of the axes "
                        f"{', '.join(_short(c) for c in keys)})",
                   "use the same seed and axis values in both specs, so that they draw the same runs")
    pairs = [(index[0][k], index[1][k]) for k in both]
    return keys, pairs, len(index[0]) - len(both), len(index[1]) - len(both)


def _sign_p(k: int, n: int) -> float | None:
    """Exact two-sided binomial test of k of n discordant pairs at 1/2 (McNemar's exact test); None if n = 0."""
    if n <= 0:
        return None
    from scipy.stats import binomtest

    return float(binomtest(int(k), int(n), 0.5).pvalue)


def paired_stats(pairs: Sequence[tuple[dict, dict]]) -> dict[str, Any]:
    """Paired outcome statistics of ``(run of A, run of B)`` pairs (both completed; others counted as skipped)."""
    ok = [(a, b) for a, b in pairs if a.get("status") == "ok" and b.get("status") == "ok"]
    reach_a = sum(bool(a.get("reached")) for a, _ in ok)
    reach_b = sum(bool(b.get("reached")) for _, b in ok)
    a_won = sum(bool(a.get("reached")) and not b.get("reached") for a, b in ok)
    b_won = sum(bool(b.get("reached")) and not a.get("reached") for a, b in ok)
    col_a = sum(bool(a.get("collided")) for a, _ in ok)
    col_b = sum(bool(b.get("collided")) for _, b in ok)
    col_only_a = sum(bool(a.get("collided")) and not b.get("collided") for a, b in ok)
    col_only_b = sum(bool(b.get("collided")) and not a.get("collided") for a, b in ok)
    both = [(a, b) for a, b in ok if a.get("reached") and b.get("reached")
            and a.get("time_to_source_s") is not None and b.get("time_to_source_s") is not None]
    d = np.array([float(b["time_to_source_s"]) - float(a["time_to_source_s"]) for a, b in both], dtype=float)
    nz = d[d != 0.0]
    wilcoxon_p = None
    if nz.size:
        from scipy.stats import wilcoxon

        wilcoxon_p = float(wilcoxon(nz).pvalue)
    ms = [(a.get("mean_ms_per_frame"), b.get("mean_ms_per_frame")) for a, b in ok]
    ms = np.array([(float(x), float(y)) for x, y in ms if x is not None and y is not None and x > 0 and y > 0],
                  dtype=float).reshape(-1, 2)
    return {
        "pairs": len(pairs), "pairs_ok": len(ok), "pairs_skipped": len(pairs) - len(ok),
        "ms_per_frame_median_a": float(np.median(ms[:, 0])) if len(ms) else None,
        "ms_per_frame_median_b": float(np.median(ms[:, 1])) if len(ms) else None,
        "ms_per_frame_ratio_b_over_a_median": float(np.median(ms[:, 1] / ms[:, 0])) if len(ms) else None,
        "reached_a": reach_a, "reached_b": reach_b, "a_won": a_won, "b_won": b_won,
        "reach_mcnemar_p": _sign_p(a_won, a_won + b_won),
        "collided_a": col_a, "collided_b": col_b, "collided_only_a": col_only_a, "collided_only_b": col_only_b,
        "collision_mcnemar_p": _sign_p(col_only_a, col_only_a + col_only_b),
        "both_reached": len(both), "a_faster": int((d > 0).sum()), "a_slower": int((d < 0).sum()),
        "time_equal": int((d == 0).sum()),
        "median_time_b_minus_a_s": float(np.median(d)) if d.size else None,
        "time_wilcoxon_p": wilcoxon_p,
    }


def differing_settings(rows_a: Sequence[dict], rows_b: Sequence[dict]) -> dict[str, tuple[Any, Any]]:
    """The ``options.*`` / ``scenario.*`` columns constant in each sweep whose value differs between them:
    ``{column: (value in A, value in B)}`` (a column missing from one sweep reads as None there)."""
    cols = sorted({k for r in [*rows_a, *rows_b] for k in r if k.startswith(_SETTING_PREFIXES)})
    out = {}
    for c in cols:
        va = {_key_value(r.get(c)) for r in rows_a}
        vb = {_key_value(r.get(c)) for r in rows_b}
        if len(va) == 1 and len(vb) == 1 and va != vb:
            out[c] = (rows_a[0].get(c), rows_b[0].get(c))
    return out


def _fmt_p(p: float | None) -> str:
    return "–" if p is None else (f"{p:.2g}" if p < 0.001 else f"{p:.3f}")


def _row(label: Sequence[str], s: dict) -> list:
    t = s["median_time_b_minus_a_s"]
    return [*label, s["pairs_ok"], f"{s['reached_a']} / {s['reached_b']}", f"{s['a_won']} / {s['b_won']}",
            _fmt_p(s["reach_mcnemar_p"]), f"{s['collided_a']} / {s['collided_b']}", _fmt_p(s["collision_mcnemar_p"]),
            s["both_reached"], f"{s['a_faster']} / {s['a_slower']}", "–" if t is None else f"{t:+.2f}",
            _fmt_p(s["time_wilcoxon_p"]), _ms(s["ms_per_frame_median_a"], s["ms_per_frame_median_b"],
                                              s["ms_per_frame_ratio_b_over_a_median"])]


def _ms(a: float | None, b: float | None, ratio: float | None) -> str:
    return "–" if a is None or b is None else f"{a:.2f} / {b:.2f} ({ratio:.2f}x)"


def _header(la: str, lb: str) -> list[str]:
    return ["pairs", f"reached {la} / {lb}", f"only {la} / only {lb} reached", "McNemar p",
            f"collided {la} / {lb}", "McNemar p (collisions)", "both reached", f"{la} faster / slower",
            f"median t({lb}) - t({la}) s", "Wilcoxon p", f"perception ms/frame {la} / {lb} (median of {lb}/{la})"]


def _paired_keys(pairs: Sequence[tuple[dict, dict]], keys: Sequence[str]) -> list[str]:
    """The shared axes to group the pairs by: 2..12 levels, starts / scenes / seeds not (as sweep-report)."""
    out = []
    for c in keys:
        if c in _NOT_GROUPED:
            continue
        levels = {_key_value(a.get(c)) for a, _ in pairs}
        if 2 <= len(levels) <= MAX_LEVELS:
            out.append(c)
    return out


def sweep_compare(folder_a: str | Path, folder_b: str | Path, *, out: str | Path | None = None,
                  labels: tuple[str, str] | None = None) -> tuple[Path, Path]:
    """Write the paired comparison of the sweeps in ``folder_a`` and ``folder_b`` (default folder:
    ``folder_a/compare-<folder_b's name>``); ``labels``: the two sweeps' names in the tables (default: their
    folder names). Returns the paths of ``report.md`` and ``report.html``."""
    folder_a, folder_b = Path(folder_a), Path(folder_b)
    la, lb = labels if labels is not None else (folder_a.name, folder_b.name)
    if not la or not lb or la == lb:
        raise _err("labels", f"the two labels must be non-empty and different, got {la!r} and {lb!r}",
                   "pass two names, e.g. --labels new,old")
    rows_a, rows_b = load_rows(folder_a), load_rows(folder_b)
    for name, rows, folder in (("A", rows_a, folder_a), ("B", rows_b, folder_b)):
        if not rows:
            raise _err(name, f"{folder}/runs.parquet has no rows", "run the sweep (or let it finish) first")
    keys, pairs, un_a, un_b = pair_runs(rows_a, rows_b)
    dest = Path(out) if out is not None else folder_a / f"compare-{folder_b.name}"
    dest.mkdir(parents=True, exist_ok=True)
    diff = differing_settings(rows_a, rows_b)
    total = paired_stats(pairs)
    rep = Report(f"Paired comparison: {la} against {lb}")
    rep.paragraph(f"{la}: {folder_a}; {lb}: {folder_b}. {len(pairs)} runs paired on the shared axes "
                  f"({', '.join(_short(c) for c in keys)}); {un_a} runs of {la} and {un_b} of {lb} have no twin; "
                  f"{total['pairs_skipped']} pairs left out because a run raised an error. McNemar: exact two-sided "
                  f"binomial test of the discordant pairs; Wilcoxon: two-sided signed-rank test of the time "
                  f"differences over the pairs where both reached (ties left out). Perception ms: each run's "
                  f"mean_ms_per_frame, wall-clock (compare sweeps run on the same machine at a similar load; in the "
                  f"fast loop it is the run's lockstep batch's average, over runs of possibly several groups).")
    if diff:
        rep.heading("What differs")
        shown = lambda v: "not set (the default)" if v is None else json.dumps(v, default=str)  # noqa: E731
        rep.table(["setting", la, lb], [[c, shown(va), shown(vb)] for c, (va, vb) in diff.items()])
    else:
        rep.paragraph("No option or scenario setting differs between the two sweeps' rows (the code or the models "
                      "may: check the runs' model fingerprints).")
    rep.heading("All pairs")
    rep.table(["group", *_header(la, lb)], [_row(["all"], total)])
    summary: dict[str, Any] = {"a": str(folder_a), "b": str(folder_b), "labels": [la, lb], "paired_on": keys,
                               "unpaired_a": un_a, "unpaired_b": un_b,
                               "differs": {c: [va, vb] for c, (va, vb) in diff.items()}, "all": total,
                               "by_axis": {}}
    for k in _paired_keys(pairs, keys):
        by = _groups([{"_pair": p, k: p[0].get(k)} for p in pairs], [k])
        rep.heading(f"Per {_short(k)}")
        rep.table([_short(k), *_header(la, lb)],
                  [_row([_label(v[0])], paired_stats([g["_pair"] for g in gs])) for v, gs in by.items()])
        summary["by_axis"][k] = {_key_value(v[0]): paired_stats([g["_pair"] for g in gs]) for v, gs in by.items()}
    md, page = rep.write(dest)
    atomic_write_json(dest / "summary.json", summary)
    return md, page

