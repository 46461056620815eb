"""Sub-pixel phase correction of a detector's box centres ("pixel locking").

A detector's box centre error is not white: it depends on where the robot sits relative to the
network's finest stride grid (stride 8 in network-input pixels for YOLOv10 and RT-DETR-tiny). DFL and
query regressions are biased toward the anchor cell, and the bias repeats with the grid's period. On
the shipped YOLOv10 a 2-D Fourier series in the two phases explains about half of the y error's
variance on fresh frames (measured in docs/perception.md, "Sub-pixel phase correction").

:class:`PhaseCorrection` is that series: for the box centre (u, v) in network-input pixels, phases
phi_u = 2 pi u / P and phi_v = 2 pi v / P (P = ``period_input_px``), and harmonics (hx, hy), the shift in
map px is sum_k c_k f_k(phi_u, phi_v) per axis, with f the products cos/sin(hx phi_u) x cos/sin(hy phi_v)
(a harmonic 0 contributes the factor 1). It is added to the box after the constant centre correction.
The phases are taken in the network's own input pixels, so a crop of the input aligned to the largest
stride (:class:`~sourceseek.experiments.sweep_fast.RoiDetector`) sees the same correction.

Stored in the ONNX model's sourceseek metadata as ``phase_correction`` (JSON, :meth:`PhaseCorrection.to_json`);
fitted offline by :func:`sourceseek.perception.training.calibrate_phase_correction` on frames that no
benchmark uses. This module is runtime: numpy only.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from sourceseek.errors import SourceseekError

TABLE_SIZE = 64  # samples per period and axis of the lookup table the runtime interpolates

__all__ = ["PhaseCorrection", "PhaseCorrectionError", "default_harmonics", "fit_phase_correction"]


class PhaseCorrectionError(SourceseekError, ValueError):
    """A phase correction that cannot be used (bad metadata, bad fit input)."""


def default_harmonics(max_harmonic: int = 3, max_order: int = 4) -> tuple[tuple[int, int], ...]:
    """The (hx, hy) pairs with 0 <= hx, hy <= ``max_harmonic`` and hx + hy <= ``max_order``, (0, 0) first:
    37 basis functions at the defaults (the constant, 12 one-axis and 24 mixed terms)."""
    pairs = [(hx, hy) for hx in range(max_harmonic + 1) for hy in range(max_harmonic + 1) if hx + hy <= max_order]
    pairs.sort(key=lambda p: (p[0] + p[1], p))
    return tuple(pairs)


def _n_funcs(hx: int, hy: int) -> int:
    return (2 if hx else 1) * (2 if hy else 1)


def _features(harmonics, period: float, u: np.ndarray, v: np.ndarray) -> np.ndarray:
    """(N, K) basis functions at centres (u, v) in network-input px (used to fit and to build the runtime's
    table; the runtime itself interpolates the table, :meth:`PhaseCorrection.shift_map_px`)."""
    pu = (2.0 * math.pi / period) * np.asarray(u, dtype=np.float64)
    pv = (2.0 * math.pi / period) * np.asarray(v, dtype=np.float64)
    ones = np.ones_like(pu)
    top = max([max(h) for h in harmonics] + [0])
    cu = {h: (np.cos(h * pu), np.sin(h * pu)) for h in range(1, top + 1)}
    cv = {h: (np.cos(h * pv), np.sin(h * pv)) for h in range(1, top + 1)}
    cols = []
    for hx, hy in harmonics:
        fx = cu[hx] if hx else (ones,)
        fy = cv[hy] if hy else (ones,)
        for a in fx:
            for b in fy:
                cols.append(a * b)
    return np.stack(cols, axis=-1)


@dataclass(frozen=True)
class PhaseCorrection:
    """A position-phase-dependent shift of box centres (see the module docstring).

    period_input_px: the grid period P in network-input px (8: the finest stride);
    harmonics: (hx, hy) pairs, in the order of the coefficients' blocks;
    coef_x, coef_y: the coefficients (map px), one per basis function (2 x 2 per mixed pair, 2 per
    one-axis pair, 1 for (0, 0)); fit: how it was fitted and what it measured (free-form, for the card).
    """

    period_input_px: float
    harmonics: tuple[tuple[int, int], ...]
    coef_x: tuple[float, ...]
    coef_y: tuple[float, ...]
    fit: Any = None

    def __post_init__(self):
        p = self.period_input_px
        if isinstance(p, bool) or not isinstance(p, (int, float)) or not math.isfinite(p) or p <= 0:
            raise PhaseCorrectionError(f"phase_correction.period_input_px must be a number > 0, got {p!r}. "
                                       f"Fix: 8 (the finest stride of the network, in input px)")
        try:
            harm = tuple((int(h[0]), int(h[1])) for h in self.harmonics)
        except (TypeError, ValueError, IndexError):
            raise PhaseCorrectionError(f"phase_correction.harmonics must be (hx, hy) pairs of integers, got "
                                       f"{self.harmonics!r}. Fix: e.g. [[0, 0], [1, 0], [0, 1]]") from None
        if any(h[0] < 0 or h[1] < 0 for h in harm) or len(set(harm)) != len(harm):
            raise PhaseCorrectionError(f"phase_correction.harmonics must be distinct pairs of integers >= 0, got "
                                       f"{harm!r}. Fix: refit it (sourceseek.perception.training."
                                       f"calibrate_phase_correction)")
        k = sum(_n_funcs(*h) for h in harm)
        cx = np.asarray(self.coef_x, dtype=np.float64).ravel()
        cy = np.asarray(self.coef_y, dtype=np.float64).ravel()
        for name, c in (("coef_x", cx), ("coef_y", cy)):
            if c.size != k or not np.all(np.isfinite(c)):
                raise PhaseCorrectionError(f"phase_correction.{name} must hold {k} finite numbers (one per basis "
                                           f"function of {len(harm)} harmonics), got {c.size}. Fix: refit it "
                                           f"(sourceseek.perception.training.calibrate_phase_correction)")
        object.__setattr__(self, "period_input_px", float(p))
        object.__setattr__(self, "harmonics", harm)
        object.__setattr__(self, "coef_x", tuple(float(v) for v in cx))
        object.__setattr__(self, "coef_y", tuple(float(v) for v in cy))
        B = np.stack([cx, cy], axis=1)
        object.__setattr__(self, "_B", B)
        # the series sampled on a TABLE_SIZE x TABLE_SIZE grid over one period cell, (u, v, axis); see shift_map_px
        g = np.arange(TABLE_SIZE) * (float(p) / TABLE_SIZE)
        gu, gv = np.meshgrid(g, g, indexing="ij")
        table = (_features(harm, float(p), gu.ravel(), gv.ravel()) @ B).reshape(TABLE_SIZE, TABLE_SIZE, 2)
        object.__setattr__(self, "_table", table)

    def features(self, centres_input_px: np.ndarray) -> np.ndarray:
        """(N, K) basis functions at (N, 2) box centres in network-input px."""
        c = np.asarray(centres_input_px, dtype=np.float64).reshape(-1, 2)
        return _features(self.harmonics, self.period_input_px, c[:, 0], c[:, 1])

    def series_map_px(self, centres_input_px: np.ndarray) -> np.ndarray:
        """(N, 2) the Fourier series itself at (N, 2) centres in network-input px (what the fit fitted)."""
        return self.features(centres_input_px) @ self._B

    def shift_map_px(self, centres_input_px: np.ndarray) -> np.ndarray:
        """(N, 2) shifts (map px) to add to boxes whose centres are at (N, 2) network-input px.

        The series is evaluated by bilinear interpolation in its table over one period cell (TABLE_SIZE^2
        samples, computed once; within 0.001 px of :meth:`series_map_px` for harmonics up to 3): a few
        elementwise operations per box (+0.06 ms per decoded frame, measured: docs/perception.md), and exact
        IEEE arithmetic, so a row's
        result does not depend on the other rows of the batch (no trigonometric kernel whose vector and
        scalar paths round differently)."""
        c = np.asarray(centres_input_px, dtype=np.float64).reshape(-1, 2)
        t = c * (TABLE_SIZE / self.period_input_px)
        f = np.floor(t)
        w = t - f
        i = np.where(np.isfinite(f), f, 0.0).astype(np.int64) % TABLE_SIZE
        j = (i + 1) % TABLE_SIZE
        T = self._table
        wu, wv = w[:, :1], w[:, 1:]
        return ((1.0 - wu) * ((1.0 - wv) * T[i[:, 0], i[:, 1]] + wv * T[i[:, 0], j[:, 1]])
                + wu * ((1.0 - wv) * T[j[:, 0], i[:, 1]] + wv * T[j[:, 0], j[:, 1]]))

    def to_json(self) -> str:
        return json.dumps({"period_input_px": self.period_input_px, "harmonics": [list(h) for h in self.harmonics],
                           "coef_x": [round(v, 6) for v in self.coef_x],
                           "coef_y": [round(v, 6) for v in self.coef_y], "fit": self.fit})

    @classmethod
    def from_json(cls, text: str) -> "PhaseCorrection":
        try:
            d = json.loads(text)
            return cls(period_input_px=d["period_input_px"], harmonics=d["harmonics"], coef_x=d["coef_x"],
                       coef_y=d["coef_y"], fit=d.get("fit"))
        except PhaseCorrectionError:
            raise
        except (ValueError, KeyError, TypeError) as exc:
            raise PhaseCorrectionError(f"phase_correction metadata is not a valid correction ({type(exc).__name__}: "
                                       f"{exc}). Fix: refit it (sourceseek.perception.training."
                                       f"calibrate_phase_correction) or remove the entry") from None


def fit_phase_correction(centres_input_px: np.ndarray, errors_map_px: np.ndarray, *, period_input_px: float = 8.0,
                         harmonics: tuple[tuple[int, int], ...] | None = None, ridge: float = 1e-3,
                         holdout_fraction: float = 0.5, seed: int = 0) -> PhaseCorrection:
    """Least-squares fit (ridge ``ridge`` x N on the non-constant terms) of the errors (estimate - truth,
    map px) as a function of the estimated centres (network-input px); the correction is minus the fit.

    A ``holdout_fraction`` of the frames is held out first to measure the correction (RMSE before and
    after, recorded in ``fit``); the returned correction is then refitted on every frame."""
    c = np.asarray(centres_input_px, dtype=np.float64).reshape(-1, 2)
    e = np.asarray(errors_map_px, dtype=np.float64).reshape(-1, 2)
    if c.shape[0] != e.shape[0]:
        raise PhaseCorrectionError(f"fit_phase_correction: {c.shape[0]} centres but {e.shape[0]} errors. Fix: pass "
                                   f"one error per centre")
    ok = np.all(np.isfinite(c), axis=1) & np.all(np.isfinite(e), axis=1)
    c, e = c[ok], e[ok]
    harm = default_harmonics() if harmonics is None else tuple(harmonics)
    k = sum(_n_funcs(*h) for h in harm)
    if c.shape[0] < 4 * k:
        raise PhaseCorrectionError(f"fit_phase_correction: {c.shape[0]} usable frames for {k} coefficients per axis; "
                                   f"need at least {4 * k}. Fix: fit on more frames")
    if not 0.0 <= holdout_fraction < 1.0:
        raise PhaseCorrectionError(f"fit_phase_correction: holdout_fraction must be in [0, 1), got {holdout_fraction}")

    def solve(X, y):
        reg = ridge * X.shape[0] * np.eye(X.shape[1])
        reg[0, 0] = 0.0 if harm and harm[0] == (0, 0) else reg[0, 0]
        return np.linalg.solve(X.T @ X + reg, X.T @ y)

    X = _features(harm, period_input_px, c[:, 0], c[:, 1])
    rmse = lambda r: float(np.sqrt(np.mean(np.sum(r ** 2, axis=1))))  # noqa: E731
    fit: dict[str, Any] = {"frames": int(c.shape[0]), "ridge": ridge, "basis_functions": k}
    if holdout_fraction > 0:
        idx = np.random.default_rng(seed).permutation(c.shape[0])
        n_te = int(round(holdout_fraction * c.shape[0]))
        te, tr = idx[:n_te], idx[n_te:]
        before, after = e[te], e[te] - X[te] @ solve(X[tr], e[tr])
        fit.update({"holdout_frames": int(te.size), "holdout_rmse_before_px": round(rmse(before), 4),
                    "holdout_rmse_after_px": round(rmse(after), 4)})
        for ax, name in enumerate("xy"):
            fit[f"holdout_rmse_{name}_before_px"] = round(rmse(before[:, ax:ax + 1]), 4)
            fit[f"holdout_rmse_{name}_after_px"] = round(rmse(after[:, ax:ax + 1]), 4)
    B = solve(X, e)
    return PhaseCorrection(period_input_px=float(period_input_px), harmonics=harm, coef_x=tuple(-B[:, 0]),
                           coef_y=tuple(-B[:, 1]), fit=fit)
