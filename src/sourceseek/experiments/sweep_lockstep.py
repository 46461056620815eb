"""The vectorised lockstep driver of the fast sweep loop: B runs of one scene as one numpy state.

:func:`run_lockstep` advances B closed-loop runs that share the scene's controller (obstacle,
source, field, gains, ``dt``, horizon, loop configuration, camera rate, baseline) on one time grid:
the controller's flow step, flow and jump sets are evaluated for all B robots at once
(:meth:`~sourceseek.control.controller.ExtremumSeeker.build_batch` with the sampled measurement),
and at every camera frame the B frames go through the perception as one batch
(:meth:`sourceseek.experiments.sweep_fast.LockstepPerception.perceive`). The runs may differ in
their start, renderer seed, background and occlusion.

Semantics are those of :func:`sourceseek.closedloop.simulate.simulate` with the camera-in-the-loop
measurement, step for step:

- the solver's rules of :func:`sourceseek.hybrid.solve` (flow or jump priority, the jump sub-steps at
  one grid time, the horizons ``t_final`` / ``j_max`` / ``max_steps``, a state in neither C nor D, a
  non-finite state, the terminal events ``collided`` and ``reached`` on the true position), per robot;
  every robot flows once per grid time unless it has ended, so all robots share the grid time;
- each robot's frames go through its own :class:`~sourceseek.control.CallbackMeasurement` and the
  same frame sampler as the standard loop (``_FrameSampler``: frame clock, gate prior, latency,
  dead-reckoned or held estimate), so gate decisions, latencies and the frame log are the standard
  loop's code; with the loop's in-gate score (``gate_score``) the measurement's ``in_gate_fn`` decodes the
  weaker boxes of the frame it just took from the batch's kept output of that frame
  (:func:`in_gate_frame`);
- a motion-blurred camera (``Camera.label_delay_s`` = d > 0, the ``mild`` and ``harsh`` presets) as in
  :func:`~sourceseek.closedloop.camera.make_measurement`: at a frame the robot's velocity u comes from the
  sampler's own ``velocity(x)`` (u at p_hat and the mode, the standard loop's function), the frame is
  rendered at the mid-exposure label p - u d streaked along u (out of view when the label is off the map),
  and the sampler refers the estimate to t - d (the half-exposure delay in the latency path);
- each robot gets its own :class:`~sourceseek.hybrid.HybridSolution` (the full arc, jump times,
  event times, chattering warning) and its own saturation count, so its summary is computed by the
  same :meth:`ClosedLoopResult.summary` as any run.

What differs from the standard loop is floating-point order only (numpy over robots instead of
Python floats; the batched onnxruntime calls), which moves positions by ~1e-12 px per step; the
tests compare outcomes, frames, jumps and positions with the standard loop. Wall times per run are
the group's wall time divided by B (the runs share every step).
"""

from __future__ import annotations

import math
import time
from typing import Any, Sequence

import numpy as np

from ..control.measurement import FRAME_STAGES

__all__ = ["run_lockstep", "lockstep_key", "vectorisable", "frame_estimate", "in_gate_frame", "run_camera"]


def frame_estimate(r: dict, t_render_ms: float):
    """One perceived frame (``r`` from :meth:`~sourceseek.experiments.sweep_fast.LockstepPerception.perceive`)
    as the measurement's FrameEstimate, the frame log's row included: compute time = the perception's own
    share of the lockstep batch, render excluded, as in the standard loop."""
    from ..control import FrameEstimate

    tm = dict(r["timings"])
    compute = float(tm["total"])
    tm["render"] = t_render_ms
    tm["total"] = compute + t_render_ms
    return FrameEstimate(r["position_px"], compute, model=r["model"], confidence=r["confidence"],
                         n_detections=r["n_detections"], timings_ms=tm)


class _KeptOutput:
    """One frame's network output of one detector, as :func:`~sourceseek.perception.estimators.in_gate_estimate`
    reads a detector: its calibrated threshold and its boxes at a lower score (``candidates``), decoded again from
    the batch's output (a crop's offset mapped back to map px as the confident boxes were): no second inference."""

    def __init__(self, det, output: np.ndarray, offset):
        self.det, self.output, self.offset = det, output, offset
        self.conf_threshold = det.conf_threshold

    def candidates(self, min_score: float):
        return self.det.candidates_from(self.output, min_score, offset=self.offset)


class _KeptFrame:
    """What :func:`~sourceseek.perception.estimators.in_gate_estimate` reads of an estimator after a frame: the
    detector that ran on it (``last_ran``), that detector's kept output, the map size."""

    def __init__(self, name: str, kept: _KeptOutput, map_size_px):
        self.detectors = {name: kept}
        self.last_ran = (name,)
        self.map_size_px = map_size_px


def in_gate_frame(est, raw, prior_px, radius_px: float, min_score: float):
    """The loop's in-gate box (``LoopConfig.gate_score``) of one frame of a lockstep batch, as the standard loop's
    ``in_gate_fn`` finds it: :func:`~sourceseek.perception.estimators.in_gate_estimate` (relative: ``min_score`` a
    fraction of the detector's calibrated threshold) on the boxes of the detector that ran on the frame, decoded
    again from ``raw`` (:meth:`LockstepPerception.perceive`'s: detector, output, crop offset). Returns the
    measurement's FrameEstimate (its decode's time as compute time) or None (no box, or no output kept)."""
    if raw is None:
        return None
    from ..closedloop.camera import frame_estimate as std_frame_estimate
    from ..perception.estimators import in_gate_estimate

    name, output, offset = raw
    shim = _KeptFrame(name, _KeptOutput(est.detectors[name], output, offset), est.map_size_px)
    r = in_gate_estimate(shim, prior_px, radius_px, min_score, relative=True)
    return None if r is None else std_frame_estimate(r, 0.0)


def vectorisable(run) -> bool:
    """Whether the vectorised driver implements ``run``: one obstacle (the batched controller has one
    mode) and a camera rate > 0 (frames on a shared clock); any loop preset, odometry error, latency and
    camera model (motion blur included)."""
    sc = run.scenario
    obstacles = sc.get("obstacle")
    if isinstance(obstacles, list) and len(obstacles) != 1:
        return False
    o = run.options
    if not o.get("camera_rate_hz"):
        return False
    return True


def lockstep_key(run) -> str:
    """Runs with the same key share the controller, the grid and the loop: one vectorised group.
    Everything but the start, the renderer seed, the background, the occlusion and the render-only
    tables (world, camera, degrade) must be equal."""
    import json

    sc = {k: v for k, v in run.scenario.items() if k not in ("robot", "world", "camera", "degrade")}
    sim = dict(sc.get("sim", {}))
    sim.pop("seed", None)
    sc["sim"] = sim
    opts = {k: v for k, v in run.options.items() if k not in ("seed", "background", "occlusion")}
    return json.dumps({"sc": sc, "o": opts, "b": run.baseline, "t": run.t_final}, sort_keys=True, default=str)


def run_lockstep(runs: Sequence, perc) -> list[dict]:
    """Rows of ``runs`` (RunSpecs with one :func:`lockstep_key`), advanced together; ``perc`` is the
    group's :class:`~sourceseek.experiments.sweep_fast.LockstepPerception`. A run whose setup raises
    becomes an error row; an error inside the shared loop makes every run of the group an error row."""
    import traceback

    from .sweep_rows import params_row

    t_start = time.perf_counter()
    rows: list[dict | None] = [None] * len(runs)
    setups: list[tuple[int, Any]] = []
    for k, run in enumerate(runs):
        try:
            setups.append((k, _setup(run, perc)))
        except Exception as exc:
            row = params_row(run)
            row.update(status="error", error=f"{type(exc).__name__}: {exc}\n{traceback.format_exc(limit=3)}",
                       run_wall_s=0.0)
            rows[k] = row
    if setups:
        try:
            results = _advance([s for _, s in setups], perc)
            wall = time.perf_counter() - t_start
            for (k, s), res in zip(setups, results):
                rows[k] = _row(runs[k], s, res, wall / len(setups))
        except Exception as exc:
            msg = f"{type(exc).__name__}: {exc}\n{traceback.format_exc(limit=4)}"
            for k, _ in setups:
                row = params_row(runs[k])
                row.update(status="error", error=msg, run_wall_s=time.perf_counter() - t_start)
                rows[k] = row
    return rows  # type: ignore[return-value]


class _Robot:
    """One run of the group: its scene, options, camera, measurement and frame sampler."""

    def __init__(self, sc, opts, cam, meas, sampler, start_px, mu_angle):
        self.sc, self.opts, self.cam, self.meas, self.sampler = sc, opts, cam, meas, sampler
        self.start_px, self.mu_angle = start_px, mu_angle
        self.counts = {"roi": 0, "full": 0}
        self.now: dict | None = None  # this frame's perception result, set before the sampler runs
        self.raw = None  # the last frame's kept network output (the in-gate score asks about that frame)


def run_camera(run, render_scale: float):
    """A sweep run's scenario, LoopOptions, the scenario as the camera sees it (background and occlusion
    of the options applied) and its Camera (renderer seed: the options' or ``sim.seed``), as
    :func:`~sourceseek.closedloop.camera.make_measurement` builds them."""
    from ..closedloop.camera import LoopOptions
    from ..world import Camera
    from ..world.scenario import Scenario

    sc = Scenario.from_dict(run.scenario, origin=f"run {run.run_id}")
    opts = LoopOptions(**run.options)
    scen = opts.camera_scenario(sc)
    seed = sc.sim.seed if opts.seed is None else int(opts.seed)
    return sc, opts, scen, Camera.from_scenario(scen, scale=render_scale, seed=seed)


def _setup(run, perc) -> _Robot:
    from ..closedloop.camera import OUT_OF_VIEW
    from ..closedloop.simulate import outward_mu_angle
    from ..control import CallbackMeasurement

    sc, opts, scen, cam = run_camera(run, perc.est.render_scale)
    holder: dict[str, _Robot] = {}

    def frame_fn(true_px, t, frame_index):
        # with motion blur true_px is the mid-exposure label the measurement computed from the velocity the
        # sampler handed it; the driver rendered the frame at the label it computed the same way (checked)
        rb = holder["r"]
        rb.raw = None
        if not scen.map.contains(true_px):
            return OUT_OF_VIEW
        r, rb.now = rb.now, None
        if r is None:
            raise RuntimeError(f"lockstep: frame {frame_index} of run {run.run_id} was not perceived")
        if not np.array_equal(r["label_px"], true_px):
            raise RuntimeError(f"lockstep: frame {frame_index} of run {run.run_id} was rendered at "
                               f"{tuple(r['label_px'])} px, the measurement asks about {tuple(true_px)} px")
        rb.raw = r["raw"]
        rb.counts["full" if r["full_frame"] else "roi"] += 1
        return frame_estimate(r, r["render_ms"])

    def in_gate_fn(prior_px, radius_px, min_score):
        """A weaker box of the frame frame_fn just took inside the gate (LoopConfig.gate_score), from the batch's
        kept output of that frame; None without one."""
        return in_gate_frame(perc.est, holder["r"].raw, prior_px, radius_px, min_score)

    loop = opts.loop_config
    meas = CallbackMeasurement(frame_fn, rate_hz=opts.camera_rate_hz or None, loop=loop,
                               label_delay_s=cam.label_delay_s,
                               in_gate_fn=in_gate_fn if loop.gate_score is not None else None)
    meas.reset()
    start = sc.robot.start
    rb = _Robot(scen, opts, cam, meas, None, tuple(float(v) for v in start), float(outward_mu_angle(sc, start)))
    rb.sc_controller = sc  # the scenario as simulate() gets it (the world tables only matter to the camera)
    rb.baseline = run.baseline
    rb.t_final = float(sc.sim.t_final if run.t_final is None else run.t_final)
    holder["r"] = rb
    return rb


def _advance(robots: list[_Robot], perc) -> list[dict]:
    """The shared solver loop (see the module docstring). Returns per robot the arc and its end."""
    from ..closedloop.simulate import build_controller, scene_events
    from ..control.seeker_parts import _FrameSampler, velocity_fn
    from ..hybrid.solution import Termination
    from ..limits import check_steps
    from ..units import PX_PER_UNIT, px_to_units
    from ..world.render import render_frames

    B = len(robots)
    sc = robots[0].sc_controller
    run0 = robots[0]
    baseline = getattr(run0, "baseline", None)
    dt = float(sc.sim.dt)
    t_end = float(run0.t_final)
    check_steps(t_end, dt, field="t_final")
    seeker = build_controller(sc, baseline=baseline)
    hds = seeker.build_batch(run0.meas, per_copy_stats=B)
    # each robot's frame sampler as ExtremumSeeker.build makes it: with motion blur it asks the robot's velocity
    # at the frame of the same scalar velocity(x) (u at p_hat and the mode), so labels and delays are the standard
    # loop's; the robots share the controller (one lockstep key), hence one velocity function
    velocity = velocity_fn(seeker.params, seeker.scalar_V(None), 5, 6, lambda x: int(x[4]))
    for r in robots:
        r.sampler = _FrameSampler(r.meas, t0=0.0, dt=dt, velocity=velocity)
    sysb = hds.system
    sets, G, step = sysb.sets, sysb.jump_map, sysb.flow_step
    vsat = hds.stats.v_saturated
    j_max = int(sc.sim.max_jumps)
    jump_first = seeker.params.priority == "jump"
    evs = scene_events(sc, batched=True, stop="reach")
    starts = np.array([px_to_units(r.start_px) for r in robots], dtype=float)
    X = np.asfortranarray(hds.initial_state(starts, mu_angle=np.array([r.mu_angle for r in robots])))
    n = X.shape[1]
    eps_t = 1e-12 * max(1.0, abs(t_end))
    max_steps = int(math.ceil(t_end / dt)) * 2 + 4 * j_max + 16
    W, H = sc.map.width, sc.map.height

    alive = np.ones(B, dtype=bool)
    jj = np.zeros(B, dtype=np.int64)
    n_steps = np.zeros(B, dtype=np.int64)
    cause: list[Any] = [None] * B
    event_name: list[str | None] = [None] * B
    event_times: list[dict[str, float]] = [{} for _ in range(B)]
    jump_times: list[list[float]] = [[] for _ in range(B)]
    vsat_end = np.zeros(B, dtype=np.int64)
    rec_t: list[float] = []
    rec_x: list[np.ndarray] = []
    rec_j: list[np.ndarray] = []
    rec_m: list[np.ndarray] = []
    t_final = np.zeros(B)

    def finish(mask, why, t):
        for i in np.flatnonzero(mask & alive):
            cause[i] = why
            vsat_end[i] = vsat[i]
            t_final[i] = t
        alive[mask] = False

    def record(t, mask):
        rec_t.append(t)
        rec_x.append(X.copy())
        rec_j.append(jj.copy())
        rec_m.append(mask.copy())

    def after_change(mask, t):
        """solve()'s checks after a step or jump: finite state, then the events in order."""
        if not np.isfinite(X.sum()):
            bad = mask & ~np.isfinite(X).all(axis=1)
            if bad.any():
                finish(bad, Termination.NON_FINITE, t)
        live = mask & alive
        for e in evs:
            hit = live & np.asarray(e.fn(X, t, jj), dtype=bool)
            if not hit.any():
                continue
            for i in np.flatnonzero(hit):
                if e.name in event_times[i] and not e.terminal:
                    continue
                event_times[i].setdefault(e.name, t)
                if e.terminal:
                    event_name[i] = e.name
            if e.terminal and hit.any():
                finish(hit, Termination.EVENT, t)
                live &= ~hit

    samplers = [r.sampler for r in robots]
    next_frame = [0.0]  # the earliest next frame time of any robot (all share the clock: one value)
    pending_any = [False]

    def frames_per_robot(t, mask):
        """The frame sampler (pre_flow) of every robot in ``mask``, with the due frames perceived as one batch."""
        if t < next_frame[0] and not pending_any[0]:
            return
        due, capture = [], []
        for i in np.flatnonzero(mask):
            s = samplers[i]
            if t >= s.next_t - s.eps:
                due.append(i)
                capture.append(i)
            elif s.pending:
                due.append(i)
        if due:
            shots, where = [], []  # (camera, label, frame index, velocity) of the frames in view
            for i in capture:
                rb = robots[i]
                s = rb.sampler
                true_px = np.array((X[i, 0] * PX_PER_UNIT, X[i, 1] * PX_PER_UNIT))
                vel = None
                if s.delay > 0.0:  # motion blur: Measurement.frame's mid-exposure label, from the sampler's velocity
                    ux, uy = s.velocity(X[i].tolist())
                    vel = np.asarray((ux * PX_PER_UNIT, uy * PX_PER_UNIT), dtype=float).reshape(2)
                    true_px = true_px - vel * s.delay
                if not rb.sc.map.contains(true_px):
                    continue
                shots.append((rb.cam, true_px, s.k, vel))  # streaked along the velocity
                where.append(i)
            if shots:
                tr = time.perf_counter()
                images = render_frames(shots)  # each the pixels of cam.render(label, k, velocity_px_s=vel)
                render_ms = (time.perf_counter() - tr) * 1e3 / len(shots)  # each frame's share of the batch
                reqs = {i: (image, (X[i, 5] * PX_PER_UNIT, X[i, 6] * PX_PER_UNIT), robots[i].meas.log.n_frames == 0)
                        for i, image in zip(where, images)}
                out = perc.perceive(reqs)
                for i, (_, label, _, _) in zip(where, shots):
                    r = out[i]
                    r["render_ms"] = render_ms
                    r["label_px"] = label
                    robots[i].now = r
            for i in due:
                x = samplers[i](X[i].tolist(), t, int(jj[i]))
                X[i, 5], X[i, 6] = x[5], x[6]
        live = [samplers[i] for i in np.flatnonzero(alive)]
        next_frame[0] = min((s.next_t - s.eps for s in live), default=math.inf)
        pending_any[0] = any(s.pending for s in live)

    vf = VectorFrames(robots, dt) if VECTOR_FRAMES and VectorFrames.applies(robots) else None
    frames = frames_per_robot if vf is None else (lambda t, mask: vf.frames(X, t, mask, alive, perc))
    for r in robots:
        r.vector_frames = vf is not None

    t, t_base, k_grid = 0.0, 0.0, 0
    frames(t, alive)
    record(t, alive)
    after_change(alive.copy(), t)
    aux = np.zeros(B)
    ticks = 0  # grid times passed: every live robot has had ticks + (its jumps) solver iterations
    all_alive = bool(alive.all())
    with np.errstate(all="ignore"):
        while alive.any():
            if ticks + 1 + int(jj[alive].max()) > max_steps or t >= t_end - eps_t or int(jj[alive].max()) >= j_max:
                slow = True  # a horizon is near: the per-robot bookkeeping of solve()
            else:
                slow = False
                C, D, vq = sets(X, t, jj)
                jump = (D & alive) if jump_first else (D & ~C & alive)
                if jump.any() or not C[alive].all():
                    slow = True
                else:
                    flowing = alive
                    aux = vq
            if slow:
                need = alive.copy()
                flowing = np.zeros(B, dtype=bool)
                while need.any():
                    n_iter = ticks + 1 + jj  # solve()'s loop counter of each robot at this iteration
                    over = need & (n_iter > max_steps)
                    if over.any():
                        finish(over, Termination.MAX_STEPS, t)
                        need &= alive
                    if t >= t_end - eps_t:
                        finish(need, Termination.T_HORIZON, t)
                        break
                    jh = need & (jj >= j_max)
                    if jh.any():
                        finish(jh, Termination.J_HORIZON, t)
                        need &= alive
                    if not need.any():
                        break
                    C, D, vq = sets(X, t, jj)
                    C, D = np.asarray(C, dtype=bool), np.asarray(D, dtype=bool)
                    jump = (need & D) if jump_first else (need & D & ~C)
                    if jump.any():
                        X[jump] = G(X[jump], t, jj[jump])
                        jj[jump] += 1
                        for i in np.flatnonzero(jump):
                            jump_times[i].append(t)
                        record(t, jump)
                        after_change(jump, t)
                    rest = need & ~jump
                    left = rest & ~D & ~C
                    if left.any():
                        finish(left, Termination.LEFT_SETS, t)
                    fl = rest & ~left
                    flowing |= fl
                    aux[fl] = vq[fl]
                    need = jump & alive
                flowing &= alive
                if not flowing.any():
                    continue
            h = dt if t + dt <= t_end + eps_t else t_end - t
            Xn = step(X, t, jj, h, aux)
            if all_alive and flowing is alive:
                X = Xn
            else:
                X[flowing] = Xn[flowing]
            if h == dt:
                k_grid += 1
                t = t_base + k_grid * dt
            else:
                t = t + h
                t_base, k_grid = t, 0
            ticks += 1
            n_steps[flowing] += 1
            frames(t, flowing)
            record(t, flowing)
            after_change(flowing, t)
            all_alive = bool(alive.all())
    if vf is not None:
        vf.finish()
    T = np.asarray(rec_t)
    Xr = np.stack(rec_x)
    Jr = np.stack(rec_j)
    Mr = np.stack(rec_m)
    out = []
    for i in range(B):
        sel = Mr[:, i]
        out.append({"t": T[sel], "x": Xr[sel, i, :n], "j": Jr[sel, i], "jump_times": np.asarray(jump_times[i]),
                    "cause": cause[i], "event": event_name[i], "event_times": event_times[i],
                    "n_steps": int(n_steps[i]), "v_saturated": int(vsat_end[i]), "t_final": float(t_final[i]),
                    "state_names": tuple(sysb.state_names), "baseline": baseline, "dt": dt})
    return out


VECTOR_FRAMES = True
"""Whether :func:`_advance` takes the camera frames of all robots with :class:`VectorFrames` where it applies
(False: each robot's own frame sampler and measurement, the reference it is tested against)."""


class VectorFrames:
    """The camera frames of a lockstep group in numpy: what each robot's ``_FrameSampler`` and
    ``CallbackMeasurement.frame`` do at a frame, for all robots at once, where the loop has no latency and the
    camera no motion blur (the frame's estimate is used at once; the robust and paper presets, any gate).

    Per robot the same decisions and numbers: the frame clock (k, next frame time), out of view when the
    position is off the map (no image, no estimate), the perceived estimate (NaN -> none), the innovation gate
    against the estimate the controller holds (``math.hypot`` as the measurement's, the reset after
    ``gate_reset_frames`` rejections), p_hat set to an accepted estimate; each robot's :class:`FrameLog` is
    written at the end (:meth:`finish`) with the rows its measurement would have appended. Tested run for run
    against the per-robot path (tests/experiments/test_sweep_fast_frames.py)."""

    def __init__(self, robots: list, dt: float):
        from ..units import PX_PER_UNIT

        self.robots = robots
        B = len(robots)
        s0 = robots[0].sampler
        self.t0, self.rate, self.eps = s0.t0, float(s0.rate), s0.eps
        loop = robots[0].meas.loop
        self.gate, self.reset = loop.gate_px, int(loop.gate_reset_frames)
        self.px = PX_PER_UNIT
        self.W, self.H = float(robots[0].sc.map.width), float(robots[0].sc.map.height)
        self.k = np.zeros(B, dtype=np.int64)
        self.next_t = np.full(B, float(self.t0))
        self.rejected = np.zeros(B, dtype=np.int64)
        self.n_frames = np.zeros(B, dtype=np.int64)
        self.next_frame = float(self.t0)
        self.rows: list[tuple] = []  # per frame step: (t, robots, k, true px, measured px, had, gated, model, ...)

    @staticmethod
    def applies(robots) -> bool:
        """One frame clock (rate > 0, t0, eps), one loop configuration, no latency, no motion blur, the plain gate
        reset, no second opinion and no in-gate score (``gate_score``: each robot's measurement decides, asking
        its ``in_gate_fn``, on the per-robot path)."""
        s0, m0 = robots[0].sampler, robots[0].meas
        for rb in robots:
            s, m = rb.sampler, rb.meas
            if s.delay > 0.0 or not s.rate or (s.rate, s.t0, s.eps) != (s0.rate, s0.t0, s0.eps) or s.ih != 5:
                return False
            if m.loop != m0.loop or m.loop.fixed_latency_s() != 0.0 or m.label_delay_s > 0.0 or m.log.n_frames:
                return False
            if m.loop.gate_reset != "any" or m.loop.second_opinion != "off" or m.loop.gate_score is not None:
                return False
            if (rb.sc.map.width, rb.sc.map.height) != (robots[0].sc.map.width, robots[0].sc.map.height):
                return False
        return True

    def frames(self, X, t, mask, alive, perc) -> None:
        from ..world.render import render_frames

        if t < self.next_frame:
            return
        due = np.flatnonzero(mask & (t >= self.next_t - self.eps))
        if due.size:
            px = self.px
            true = X[due, 0:2] * px  # the positions and the estimates the controller holds, px
            prior = X[due, 5:7] * px
            inview = (0.0 <= true[:, 0]) & (true[:, 0] <= self.W) & (0.0 <= true[:, 1]) & (true[:, 1] <= self.H)
            n = due.size
            meas = np.full((n, 2), np.nan)
            model = np.full(n, "none", dtype="<U8")
            conf = np.zeros(n)
            ndet = np.zeros(n, dtype=np.int64)
            tms = {s: np.zeros(n) for s in FRAME_STAGES}
            seen = np.flatnonzero(inview)
            if seen.size:
                ids = due[seen]
                tr = time.perf_counter()
                images = render_frames([(self.robots[i].cam, true[j], int(self.k[i]), None) for i, j in zip(ids, seen)])
                render_ms = (time.perf_counter() - tr) * 1e3 / seen.size  # each frame's share of the batch
                out = perc.perceive_batch(ids.tolist(), np.stack(images), [tuple(p) for p in prior[seen]],
                                          (self.n_frames[ids] == 0).tolist())
                meas[seen] = out["position_px"]
                model[seen] = out["model"]
                conf[seen] = out["confidence"]
                ndet[seen] = out["n_detections"]
                tm = out["timings"]
                for st in FRAME_STAGES:  # frame_estimate's row: the perception's share, render added, total = both
                    tms[st][seen] = tm.get(st, 0.0)
                tms["render"][seen] = render_ms
                tms["total"][seen] = float(tm["total"]) + render_ms
                for i, full in zip(ids.tolist(), out["full_frame"].tolist()):
                    self.robots[i].counts["full" if full else "roi"] += 1
            had = np.isfinite(meas).all(axis=1)
            meas[~had] = np.nan
            gated = np.zeros(n, dtype=bool)
            if self.gate is not None:
                for j in np.flatnonzero(had).tolist():
                    i = due[j]
                    if math.hypot(meas[j, 0] - prior[j, 0], meas[j, 1] - prior[j, 1]) > self.gate and \
                            self.rejected[i] < self.reset:
                        gated[j] = True
                        self.rejected[i] += 1
                    else:
                        self.rejected[i] = 0
            k = self.k[due]
            self.rows.append((t, due, k, true, meas, had, gated, model, conf, ndet, inview, tms))
            kk = int(math.floor((t - self.t0) * self.rate + 1e-9)) + 1
            k_next = np.maximum(k + 1, kk)
            self.k[due] = k_next
            self.next_t[due] = self.t0 + k_next / self.rate
            self.n_frames[due] += 1
            use = had & ~gated
            if use.any():
                X[due[use], 5] = meas[use, 0] / px
                X[due[use], 6] = meas[use, 1] / px
        live = self.next_t[alive]
        self.next_frame = float(live.min()) - self.eps if live.size else math.inf

    def finish(self) -> None:
        """Write each robot's FrameLog (and gate state) from the frame steps' rows."""
        from ..control import FrameLog

        if not self.rows:
            return
        cols = list(zip(*self.rows))
        who = np.concatenate(cols[1])
        order = np.argsort(who, kind="stable")  # frame steps are in time order: each robot's frames stay in order
        cut = np.cumsum(np.bincount(who, minlength=len(self.robots)))[:-1]
        t = np.concatenate([np.full(len(d), tt) for tt, d in zip(cols[0], cols[1])])

        def per_robot(a):
            return np.split(np.concatenate(a)[order], cut)

        T, K, TRUE, MEAS = per_robot([t]), per_robot(cols[2]), per_robot(cols[3]), per_robot(cols[4])
        HAD, GATED, MODEL, CONF = per_robot(cols[5]), per_robot(cols[6]), per_robot(cols[7]), per_robot(cols[8])
        NDET, VIEW = per_robot(cols[9]), per_robot(cols[10])
        TMS = {st: per_robot([r[st] for r in cols[11]]) for st in FRAME_STAGES}
        for i, rb in enumerate(self.robots):
            m = len(T[i])
            log = FrameLog(t=T[i].tolist(), frame_index=K[i].tolist(), true_px=list(map(tuple, TRUE[i].tolist())),
                           measured_px=list(map(tuple, MEAS[i].tolist())), had_estimate=HAD[i].tolist(),
                           gated=GATED[i].tolist(), latency_s=[0.0] * m, model=MODEL[i].tolist(),
                           confidence=CONF[i].tolist(), n_detections=NDET[i].tolist(), in_view=VIEW[i].tolist(),
                           timings_ms={st: TMS[st][i].tolist() for st in FRAME_STAGES},
                           velocity_px_s=[(math.nan, math.nan)] * m, second_opinion=[False] * m,
                           in_gate=[False] * m)
            rb.meas.log = log
            rb.meas._rejected_in_row = int(self.rejected[i])


def _row(run, rb: _Robot, res: dict, wall_s: float) -> dict:
    from ..closedloop.camera import ClosedLoopResult
    from ..closedloop.simulate import SimulationResult
    from ..control import SeekerStats
    from ..hybrid.solution import HybridSolution, Termination, _jump_rate, _warn_chattering
    from .sweep_rows import flatten_summary, params_row

    row = params_row(run)
    cause = res["cause"]
    msg = cause.advice if cause is not Termination.EVENT else \
        f"terminal event {res['event']!r} fired at t={res['t_final']:g}"
    jt = res["jump_times"]
    sol = HybridSolution(t=res["t"], j=res["j"].astype(np.int64), x=res["x"], jump_times=jt, termination=cause,
                         message=msg, event=res["event"], event_times=res["event_times"], n_steps=res["n_steps"],
                         max_jump_rate=_jump_rate(jt, 1.0), zeno_window=1.0, state_names=res["state_names"])
    _warn_chattering(sol, 100.0)
    sim = SimulationResult(scenario=rb.sc_controller, baseline=res["baseline"], solution=sol,
                           stats=SeekerStats(v_saturated=res["v_saturated"]), measurement=rb.meas,
                           start_px=rb.start_px, wall_s=wall_s, frames=rb.meas.log,
                           extra={"dt": res["dt"], "mu_angle": rb.mu_angle, "stop": "reach"})
    cl = ClosedLoopResult(sim=sim, options=rb.opts, camera=rb.cam, wall_s=wall_s)
    summ = cl.summary()
    summ.pop("start_px", None)
    summ["roi_frames"] = rb.counts["roi"]
    summ["roi_full_frames"] = rb.counts["full"]
    row.update(flatten_summary(summ))
    row["status"], row["error"] = "ok", None
    row["run_wall_s"] = wall_s
    return row
