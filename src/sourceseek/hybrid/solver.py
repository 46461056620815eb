"""Fixed-step solvers for hybrid systems: :func:`solve` (one solution) and
:func:`solve_batch` (N independent copies advanced together with numpy).

Semantics: those of the HyEQ Toolbox's ``HyEQsolver`` (v3.0; the field's reference), on a fixed
grid instead of an ODE solver with event location. Where we differ it is said here:

* At each point the solver evaluates ``D`` and ``C`` at the current state. With
  ``priority="jump"`` (default, HyEQ ``rule = 1``) it jumps whenever ``x in D``, also in
  C ∩ D, without advancing ``t``; with ``priority="flow"`` (``rule = 2``) it jumps only
  when ``x in D`` and ``x not in C``, and flows from every point of C. (HyEQ's random
  ``rule = 3`` is not offered.)
* A flow step is one fixed RK4 step of length ``dt`` (the last one is clipped to end
  exactly at ``t_span[1]``), or the system's own ``flow_step``. HyEQ integrates with an
  ODE solver and stops each flow at the event "the flow must stop" (leaves C, or under
  jump priority also enters D). Here that is ``locate_jumps=True``: a step that ends
  where the flow must stop is shortened by bisection to that crossing. Without it
  (the default, and what the controller uses) the flow is checked on the grid only: a
  jump happens at the first grid point in D (late by less than ``dt``), and a flow may
  step a little beyond C before the jump.
* A jump takes no time; the pre- and post-jump states are both recorded.
* The solution ends at the first of: ``t`` reaching ``t_span[1]``, ``j`` reaching
  ``j_max`` (right after the ``j_max``-th jump, as HyEQ stops when ``j`` reaches
  ``JSPAN(end)``; a solution that starts with ``j0 >= j_max`` is the trivial arc), a state
  in neither C nor D, a non-finite state, a terminal event, or ``max_steps`` loop
  iterations. When ``t`` and ``j`` reach their horizons together, the cause is
  ``T_HORIZON`` (HyEQ's order).
* The state is always a vector: a scalar ``x0`` (HyEQ users write ``x0 = 1``) gives ``x``
  of shape (points, 1).
* ``pre_flow`` (if the system has one) is applied at ``t0`` and after every flow
  step, before anything else sees the new state (see :class:`HybridSystem`); HyEQ has
  no counterpart.
"""

from __future__ import annotations

import math
import numbers
from dataclasses import dataclass, field
from typing import Any, Callable, Iterable, Mapping

import numpy as np

from .solution import HybridSolution, Termination, _jump_rate, _warn_chattering
from .system import Event, HybridSystem

__all__ = ["solve", "solve_batch", "rk4_step", "BatchSolution"]


def rk4_step(f, x: np.ndarray, t: float, j, h: float) -> np.ndarray:
    """One classical Runge–Kutta step of ``x' = f(x, t, j)`` of length ``h``."""
    k1 = f(x, t, j)
    k2 = f(x + 0.5 * h * k1, t + 0.5 * h, j)
    k3 = f(x + 0.5 * h * k2, t + 0.5 * h, j)
    k4 = f(x + h * k3, t + h, j)
    return x + (h / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)


def _check_common(t_span, dt, priority, j_max):
    """The checked (t0, t_end, dt, j_max): times as floats, ``j_max`` an int or ``math.inf`` (no jump horizon)."""
    try:
        t0, t1 = (float(v) for v in t_span)
    except (TypeError, ValueError):
        raise ValueError(f"t_span must be (t0, t_end), got {t_span!r}") from None
    if not (math.isfinite(t0) and math.isfinite(t1)) or t1 < t0:
        raise ValueError(f"t_span must be finite with t_end >= t0, got {t_span!r}")
    if isinstance(dt, bool) or not isinstance(dt, numbers.Real) or not (math.isfinite(dt) and dt > 0):
        raise ValueError(f"dt must be a finite number > 0, got {dt!r}")
    if priority not in ("jump", "flow"):
        raise ValueError(f"priority must be 'jump' or 'flow', got {priority!r}")
    if isinstance(j_max, bool) or not isinstance(j_max, numbers.Real) or math.isnan(j_max) or j_max < 0 or (
            j_max != math.inf and int(j_max) != j_max):
        raise ValueError(f"j_max must be a non-negative integer (or math.inf: no jump horizon), got {j_max!r}")
    return t0, t1, float(dt), (math.inf if j_max == math.inf else int(j_max))


def _events(events) -> list[Event]:
    out = []
    for e in events or ():
        if isinstance(e, Event):
            out.append(e)
        elif callable(e):
            out.append(Event(getattr(e, "__name__", "event"), e, True))
        else:
            raise TypeError(f"events must be Event objects or callables, got {e!r}")
    return out


def solve(
    system: HybridSystem,
    x0,
    *,
    t_span: tuple[float, float],
    dt: float,
    j_max: int = 10_000,
    priority: str = "jump",
    events: Iterable[Event | Callable] = (),
    j0: int = 0,
    max_steps: int | None = None,
    locate_jumps: bool = False,
    locate_tol: float = 1e-12,
    zeno_rate: float | None = 100.0,
    zeno_window: float = 1.0,
    record_every: int = 1,
    progress: Callable[[float], None] | None = None,
    progress_every: int = 2000,
) -> HybridSolution:
    """Simulate one solution of ``system`` from ``x0``.

    Parameters
    ----------
    t_span:
        ``(t0, t_end)``; the solution starts at ``t0`` and stops at ``t_end``.
    dt:
        Fixed flow step (same time unit as ``t``).
    j_max:
        Jump horizon: the solution ends (J_HORIZON) as soon as ``j`` reaches it, right
        after that jump (HyEQ's ``JSPAN(end)``); ``math.inf``: none (``max_steps`` then
        bounds a Zeno solution).
    priority:
        ``"jump"`` (jump whenever in D, HyEQ ``rule = 1``) or ``"flow"`` (jump only
        from D \\ C, ``rule = 2``).
    events:
        :class:`Event` objects (or bare callables, taken as terminal events).
    locate_jumps:
        If true, a flow step that ends where the flow must stop (under jump priority:
        in D or outside C; under flow priority: outside C) is shortened by bisection (to
        ``locate_tol`` in time) to the first such point, as HyEQ's ODE event does; the
        jump (or the LEFT_SETS end) then happens there rather than at the next grid
        point, and the grid restarts from it. Under flow priority the jump is thus
        located where the flow *leaves C*, not where it enters D.
    zeno_rate, zeno_window:
        Warn (:class:`ChatteringWarning`) when more than ``zeno_rate`` jumps per unit
        time occur in some window of length ``zeno_window``; ``None`` disables it.
        The busiest rate is always stored in ``HybridSolution.max_jump_rate``.
    record_every:
        Keep every k-th flow point (all jump points and the last point are kept).
    progress:
        Called as ``progress(t)`` every ``progress_every`` steps (for progress bars).
    """
    t0, t_end, dt, j_max = _check_common(t_span, dt, priority, j_max)
    if record_every < 1:
        raise ValueError(f"record_every must be >= 1, got {record_every!r}")
    evs = _events(events)
    F, G, C, D = system.flow_map, system.jump_map, system.flow_set, system.jump_set
    pre = system.pre_flow
    opaque = system.flow_step is not None
    x0 = np.atleast_1d(np.asarray(x0, dtype=float))
    if x0.ndim != 1:
        raise ValueError(f"x0 must be a vector (or a scalar for a 1-state system), got shape {x0.shape}")
    if opaque:
        step = system.flow_step
        x = list(map(float, x0))

        def finite(v):
            return math.isfinite(math.fsum(v)) if len(v) else True
    else:
        x = x0.copy()

        def step(xx, tt, jj, hh):
            return rk4_step(F, xx, tt, jj, hh)

        def finite(v):
            return bool(np.all(np.isfinite(v)))

    jump_first = priority == "jump"
    eps_t = 1e-12 * max(1.0, abs(t_end))
    if max_steps is None:
        max_steps = int(math.ceil((t_end - t0) / dt)) * 2 + (4 * j_max if j_max != math.inf else 0) + 16
    t, j = t0, int(j0)
    t_base, k_grid = t0, 0
    sets = system.sets
    if pre is not None:
        x = pre(x, t, j)
    T: list[float] = [t]
    Jl: list[int] = [j]
    X: list[Any] = [list(x) if opaque else x.copy()]
    jump_times: list[float] = []
    event_times: dict[str, float] = {}
    cause: Termination | None = None
    event_name: str | None = None
    n_steps = 0
    n_iter = 0
    since_rec = 0

    def must_stop(xx, tt, jj) -> bool:
        """The flow cannot go on from xx: HyEQ's event (leaves C; under jump priority, or enters D)."""
        if sets is not None:
            r = sets(xx, tt, jj)
            c_, d_ = bool(r[0]), bool(r[1])
        else:
            c_ = bool(C(xx, tt, jj))
            d_ = jump_first and bool(D(xx, tt, jj))
        return (not c_) or (jump_first and d_)

    def check_events(xx, tt, jj):
        nonlocal cause, event_name
        for e in evs:
            if e.name in event_times and not e.terminal:
                continue
            if e.fn(xx, tt, jj):
                event_times.setdefault(e.name, tt)
                if e.terminal:
                    cause, event_name = Termination.EVENT, e.name
                    return True
        return False

    if not finite(x):
        cause = Termination.NON_FINITE
    elif check_events(x, t, j):
        pass
    while cause is None:
        n_iter += 1
        if n_iter > max_steps:
            cause = Termination.MAX_STEPS
            break
        if t >= t_end - eps_t:
            cause = Termination.T_HORIZON
            break
        if j >= j_max:
            cause = Termination.J_HORIZON
            break
        if sets is not None:
            res = sets(x, t, j)
            in_C, in_D = res[0], res[1]
            aux = res[2] if len(res) > 2 else None
            do_jump = in_D and (jump_first or not in_C)
        else:
            in_D = bool(D(x, t, j))
            in_C = None
            aux = None
            do_jump = in_D and (jump_first or not C(x, t, j))
        if do_jump:
            if since_rec:  # make sure the pre-jump point is on the arc
                T.append(t), Jl.append(j), X.append(list(x) if opaque else x.copy())
                since_rec = 0
            x = G(x, t, j)
            if opaque:
                x = list(x)
            j += 1
            jump_times.append(t)
            T.append(t), Jl.append(j), X.append(list(x) if opaque else np.array(x, dtype=float))
            if not finite(x):
                cause = Termination.NON_FINITE
            else:
                check_events(x, t, j)
            continue
        if not in_D and not (in_C if in_C is not None else C(x, t, j)):
            cause = Termination.LEFT_SETS
            break
        h = dt if t + dt <= t_end + eps_t else t_end - t
        x_new = step(x, t, j, h) if aux is None else step(x, t, j, h, aux)
        if locate_jumps and must_stop(x_new, t + h, j):
            # x flows (under jump priority it is in C \ D): find where the flow must stop
            lo, hi = 0.0, h
            while hi - lo > locate_tol:
                mid = 0.5 * (lo + hi)
                if must_stop(step(x, t, j, mid) if aux is None else step(x, t, j, mid, aux), t + mid, j):
                    hi = mid
                else:
                    lo = mid
            h = hi
            x_new = step(x, t, j, h) if aux is None else step(x, t, j, h, aux)
            since_rec = record_every  # force recording the located point
        if h == dt:
            k_grid += 1
            t = t_base + k_grid * dt
        else:
            t = t + h
            t_base, k_grid = t, 0
        x = x_new
        if pre is not None:
            x = pre(x, t, j)
        n_steps += 1
        since_rec += 1
        if since_rec >= record_every:
            T.append(t), Jl.append(j), X.append(list(x) if opaque else x.copy())
            since_rec = 0
        if progress is not None and n_steps % progress_every == 0:
            progress(t)
        if not finite(x):
            cause = Termination.NON_FINITE
            break
        check_events(x, t, j)
    if since_rec:
        T.append(t), Jl.append(j), X.append(list(x) if opaque else x.copy())
    if progress is not None:
        progress(t)
    jt = np.asarray(jump_times, dtype=float)
    msg = cause.advice if cause is not Termination.EVENT else f"terminal event {event_name!r} fired at t={t:g}"
    sol = HybridSolution(
        t=np.asarray(T, dtype=float), j=np.asarray(Jl, dtype=np.int64), x=np.asarray(X, dtype=float),
        jump_times=jt, termination=cause, message=msg, event=event_name, event_times=event_times,
        n_steps=n_steps, max_jump_rate=_jump_rate(jt, zeno_window), zeno_window=zeno_window,
        state_names=tuple(system.state_names) if system.state_names else None,
    )
    _warn_chattering(sol, zeno_rate)
    return sol


# =========================================================================== batched


@dataclass
class BatchSolution:
    """End states of N independent solutions advanced by :func:`solve_batch`.

    Per-copy arrays (first axis N): ``t_final``, ``j_final``, ``x_final``,
    ``termination`` (codes, see ``termination_of(i)``), ``event`` (name or ""),
    ``event_time`` (first time each copy's terminal event fired, NaN if none),
    ``n_steps``, ``tracked[name]`` (running min/max of each tracked function), and
    ``max_jump_rate`` (busiest-window jumps per unit time; only when
    ``keep_jump_times=True``).

    With ``record_every=k``, ``t_rec`` (K, N), ``j_rec`` (K, N) and ``x_rec`` (K, N, n) hold
    a strided record: row 0 is the initial state, then the state after every k-th solver
    tick, each copy at its own time and jump count (the copies' times drift apart because
    a jump takes no time). A copy that has ended holds NaN in ``t_rec`` and ``x_rec`` and
    -1 in ``j_rec``; its end state is in ``t_final`` / ``j_final`` / ``x_final``.
    """

    t_final: np.ndarray
    j_final: np.ndarray
    x_final: np.ndarray
    termination_code: np.ndarray
    event: np.ndarray
    event_time: np.ndarray
    n_steps: np.ndarray
    tracked: dict[str, np.ndarray] = field(default_factory=dict)
    jump_times: list[np.ndarray] | None = None
    max_jump_rate: np.ndarray | None = None
    t_rec: np.ndarray | None = None
    x_rec: np.ndarray | None = None
    j_rec: np.ndarray | None = None
    state_names: tuple[str, ...] | None = None

    CODES: tuple[Termination, ...] = tuple(Termination)

    @property
    def n(self) -> int:
        return int(self.t_final.size)

    def termination_of(self, i: int) -> Termination:
        return self.CODES[int(self.termination_code[i])]

    @property
    def terminations(self) -> list[Termination]:
        return [self.CODES[int(c)] for c in self.termination_code]

    def counts(self) -> dict[str, int]:
        """How many copies ended for each cause (events by name)."""
        out: dict[str, int] = {}
        for i in range(self.n):
            key = self.event[i] if self.event[i] else self.termination_of(i).value
            out[key] = out.get(key, 0) + 1
        return out


def solve_batch(
    system: HybridSystem,
    x0: np.ndarray,
    *,
    t_span: tuple[float, float],
    dt: float,
    j_max: int = 10_000,
    priority: str = "jump",
    events: Iterable[Event | Callable] = (),
    track: Mapping[str, tuple[Callable[[np.ndarray], np.ndarray], str]] | None = None,
    keep_jump_times: bool = False,
    zeno_rate: float | None = 100.0,
    zeno_window: float = 1.0,
    record_every: int | None = None,
    progress: Callable[[float], None] | None = None,
    progress_every: int = 500,
) -> BatchSolution:
    """Advance N independent copies of ``system`` from the rows of ``x0`` (N, n).

    The system's functions must be vectorised (see :class:`HybridSystem`). All
    copies use the same ``dt``; a copy that jumps does not advance in ``t`` during
    that tick, so the copies' times drift apart and each is handled with the same
    priority, horizon and termination rules as :func:`solve`. Finished copies are
    dropped from the working arrays, so the cost falls as copies terminate.

    ``track`` maps a name to ``(fn, "min" | "max")``: ``fn(X) -> (N,)`` evaluated on
    every recorded state (after each step and jump) and reduced per copy, e.g. the
    smallest clearance to an obstacle over the whole run.

    ``record_every=k`` keeps the initial state and every k-th tick (see
    :class:`BatchSolution`). There is no ``locate_jumps`` here: jumps are taken on the
    grid (see the module docstring).
    """
    t0, t_end, dt, j_max = _check_common(t_span, dt, priority, j_max)
    X0 = np.array(x0, dtype=float)
    if X0.ndim != 2:
        raise ValueError(f"solve_batch needs x0 of shape (N, n), got {X0.shape}")
    N, n = X0.shape
    evs = _events(events)
    F, G, C, D = system.flow_map, system.jump_map, system.flow_set, system.jump_set
    sets = system.sets
    if system.flow_step is not None:
        step = system.flow_step
    else:
        def step(xx, tt, jj, hh):
            return rk4_step(F, xx, tt, jj, hh)
    if system.pre_flow is not None:
        raise NotImplementedError("solve_batch does not support pre_flow hooks; use solve() for sampled systems")
    track = dict(track or {})
    for name, (fn, how) in track.items():
        if how not in ("min", "max"):
            raise ValueError(f"track[{name!r}] reduction must be 'min' or 'max', got {how!r}")
    jump_first = priority == "jump"
    eps_t = 1e-12 * max(1.0, abs(t_end))
    n_full = int(math.floor((t_end - t0) / dt * (1 + 1e-12)))
    h_last = (t_end - t0) - n_full * dt
    if h_last <= eps_t:
        h_last = 0.0
    total_flow_steps = n_full + (1 if h_last > 0 else 0)

    # outputs
    x_final = X0.copy()
    t_final = np.full(N, t0)
    j_final = np.zeros(N, dtype=np.int64)
    code = np.full(N, -1, dtype=np.int64)
    ev_name = np.array([""] * N, dtype=object)
    ev_time = np.full(N, np.nan)
    steps_out = np.zeros(N, dtype=np.int64)
    tracked = {name: np.asarray(fn(X0), dtype=float).copy() for name, (fn, how) in track.items()}
    jt_lists: list[list[float]] | None = [[] for _ in range(N)] if keep_jump_times else None
    codes = tuple(Termination)
    CODE = {c: i for i, c in enumerate(codes)}
    rec_t, rec_j, rec_x = [], [], []

    # working arrays of the active copies; the state is kept column-major (Fortran order),
    # so that the system's per-component columns X[:, i] are contiguous.
    ida = np.arange(N)
    Xa = np.asfortranarray(X0)
    ka = np.zeros(N, dtype=np.int64)  # flow steps taken
    ja = np.zeros(N, dtype=np.int64)
    trk = {name: v.copy() for name, v in tracked.items()}

    def times(k):
        return t0 + np.minimum(k * dt, t_end - t0)

    def finish(mask, cause, name=""):
        nonlocal ida, Xa, ka, ja, trk
        if not mask.any():
            return
        rows = ida[mask]
        x_final[rows] = Xa[mask]
        t_final[rows] = times(ka[mask])
        j_final[rows] = ja[mask]
        steps_out[rows] = ka[mask]
        code[rows] = CODE[cause]
        for nm, v in trk.items():
            tracked[nm][rows] = v[mask]
        if name:
            ev_name[rows] = name
            ev_time[rows] = t_final[rows]
        keep = ~mask
        ida, ka, ja = ida[keep], ka[keep], ja[keep]
        Xa = np.asfortranarray(Xa[keep])
        trk = {nm: v[keep] for nm, v in trk.items()}

    def update_tracked():
        for name, (fn, how) in track.items():
            v = fn(Xa)
            if how == "min":
                np.minimum(trk[name], v, out=trk[name])
            else:
                np.maximum(trk[name], v, out=trk[name])

    def record():
        tr, jr, xr = np.full(N, np.nan), np.full(N, -1, dtype=np.int64), np.full((N, n), np.nan)
        tr[ida], jr[ida], xr[ida] = times(ka), ja, Xa
        rec_t.append(tr), rec_j.append(jr), rec_x.append(xr)

    def after_change():
        if not np.isfinite(Xa.sum(axis=1)).all():
            finish(~np.all(np.isfinite(Xa), axis=1), Termination.NON_FINITE)
        for e in evs:
            if ida.size == 0:
                return
            hit = np.asarray(e.fn(Xa, times(ka), ja), dtype=bool)
            if e.terminal and hit.any():
                finish(hit, Termination.EVENT, e.name)

    if record_every:
        record()
    after_change()
    tick = 0
    while ida.size:
        tick += 1
        if ka.max() >= total_flow_steps:
            finish(ka >= total_flow_steps, Termination.T_HORIZON)
            if not ida.size:
                break
        if ja.max() >= j_max:  # HyEQ: a copy stops as soon as j reaches j_max
            finish(ja >= j_max, Termination.J_HORIZON)
            if not ida.size:
                break
        ta = times(ka)
        if sets is not None:
            res = sets(Xa, ta, ja)
            in_C, in_D = np.asarray(res[0], dtype=bool), np.asarray(res[1], dtype=bool)
            aux = res[2] if len(res) > 2 else None
        else:
            in_D = np.asarray(D(Xa, ta, ja), dtype=bool)
            in_C = np.asarray(C(Xa, ta, ja), dtype=bool)
            aux = None
        jumpers = in_D if jump_first else (in_D & ~in_C)
        any_jump = bool(jumpers.any())
        if not any_jump and in_C.all() and ka.max() < n_full:
            # the common case: every active copy takes a full flow step
            Xa = step(Xa, ta, ja, dt) if aux is None else step(Xa, ta, ja, dt, aux)
            ka += 1
        else:
            if any_jump:
                if jt_lists is not None:
                    for r, tt in zip(ida[jumpers], ta[jumpers]):
                        jt_lists[r].append(float(tt))
                Xa[jumpers] = G(Xa[jumpers], ta[jumpers], ja[jumpers])
                ja[jumpers] += 1
            flowers = ~jumpers & in_C
            left = ~jumpers & ~in_C & ~in_D
            if flowers.any():
                full = flowers & (ka < n_full)
                part = flowers & ~full
                if full.all():
                    Xa = step(Xa, ta, ja, dt) if aux is None else step(Xa, ta, ja, dt, aux)
                elif full.any():
                    Xa[full] = (step(Xa[full], ta[full], ja[full], dt) if aux is None
                                else step(Xa[full], ta[full], ja[full], dt, aux[full]))
                if h_last and part.any():
                    Xa[part] = (step(Xa[part], ta[part], ja[part], h_last) if aux is None
                                else step(Xa[part], ta[part], ja[part], h_last, aux[part]))
                ka = ka + flowers
            finish(left, Termination.LEFT_SETS)
            if not ida.size:
                break
        if trk:
            update_tracked()
        after_change()
        if record_every and tick % record_every == 0 and ida.size:
            record()
        if progress is not None and tick % progress_every == 0:
            progress(float(times(ka).min()) if ida.size else t_end)
    if progress is not None:
        progress(t_end)
    jt = [np.asarray(v) for v in jt_lists] if jt_lists is not None else None
    rates = np.array([_jump_rate(v, zeno_window) for v in jt]) if jt is not None else None
    if rates is not None and zeno_rate is not None and np.any(rates > zeno_rate):
        import warnings

        from .solution import ChatteringWarning
        warnings.warn(f"{int(np.sum(rates > zeno_rate))} of {N} copies exceeded {zeno_rate:g} jumps per unit time "
                      "(chattering/Zeno); widen the hysteresis, use priority='flow', or reduce dt",
                      ChatteringWarning, stacklevel=2)
    return BatchSolution(
        t_final=t_final, j_final=j_final, x_final=x_final, termination_code=code, event=ev_name,
        event_time=ev_time, n_steps=steps_out, tracked=tracked, jump_times=jt, max_jump_rate=rates,
        t_rec=np.asarray(rec_t) if record_every else None,
        x_rec=np.asarray(rec_x) if record_every else None,
        j_rec=np.asarray(rec_j) if record_every else None,
        state_names=tuple(system.state_names) if system.state_names else None,
    )
