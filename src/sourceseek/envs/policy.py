"""The hybrid extremum seeker as a ready policy for :class:`sourceseek.envs.SourceSeekEnv`.

:class:`HybridESPolicy` is the controller of :mod:`sourceseek.control` (one logic mode per
obstacle, dither mu on S^1, hysteresis sets on V), driven one environment step at a time from
the observed position estimate. It needs no gymnasium.

Per step of length dt, with p_hat the observation's ``position`` (px, converted to units):

1. jumps: while (q, p_hat) is in D (and, under flow priority, not in C), flip the mode of the
   obstacle whose alternative V is smallest (as in :mod:`sourceseek.control.multi`);
2. the action is the **step-averaged** velocity of the flow u = a omega R mu - (2k/a) V_q(p_hat) mu
   with V held over the step and mu rotating exactly: u = (a omega R - (2k/a) V I) A(omega dt) mu,
   A(theta) = (1/theta) int_0^theta Rot(-s) ds; the environment moves p by u dt, so the dither
   circle is followed exactly and only V is sampled once per step (explicit Euler in V);
3. mu is rotated by the exact angle omega dt.

The action is in px/s (the environment's unit). With exact positions and dt = 1 ms this
reproduces :func:`sourceseek.closedloop.simulate.simulate` (RK4) to within a few hundredths of a
second in the time to the source (measured: see docs/obstacles-and-gym.md).
"""

from __future__ import annotations

import math
from typing import Any, Mapping

import numpy as np

from ..closedloop.adapter import build_controller, outward_mu_angle
from ..units import PX_PER_UNIT
from ..world.scenario import Scenario, ScenarioError

__all__ = ["HybridESPolicy"]


class HybridESPolicy:
    """The paper's hybrid controller as a policy: ``action = policy(observation)``.

    scenario: the scene (the environment's ``scenario``). dt: the environment's control step (s;
    default ``scenario.sim.dt``). baseline: None (hybrid) or "smooth". Call :meth:`reset` with the
    first observation of each episode (the environment's ``reset`` does not know the policy).
    Counters: ``jumps`` (mode switches), ``v_saturations``.
    """

    def __init__(self, scenario: Scenario, *, dt: float | None = None, baseline: str | None = None):
        self.scenario = scenario
        self.dt = float(scenario.sim.dt if dt is None else dt)
        if not (math.isfinite(self.dt) and self.dt > 0):
            raise ScenarioError("dt", f"must be > 0, got {dt!r}", "use the environment's control step, e.g. 1e-3 s")
        self.seeker = build_controller(scenario, baseline=baseline)
        p = self.seeker.params
        self._M = len(self.seeker.coverings)
        if self.seeker.multi:
            from ..control.multi import scalar_V_multi

            self._V = scalar_V_multi(self.seeker, None)
        else:
            v1 = self.seeker.scalar_V(None)
            self._V = lambda qs, x, y: v1(qs[0], x, y)
        th = p.omega * self.dt
        s, c = math.sin(th), math.cos(th)
        # A(theta) mu for the clockwise rotation mu' = omega R mu: mean of Rot(-s) mu over [0, theta]
        self._A = np.array([[s / th, (1.0 - c) / th], [-(1.0 - c) / th, s / th]])
        self._rot = np.array([[c, s], [-s, c]])
        self.q: tuple[int, ...] = ()
        self.mu = np.array([1.0, 0.0])
        self.jumps = 0
        self.v_saturations = 0

    # ------------------------------------------------------------------ episode
    def reset(self, observation: Mapping[str, Any] | None = None, *, start_px=None, mu_angle: float | None = None):
        """Start an episode at the observed position (or ``start_px``): q0 from set membership,
        mu0 pointing from the map centre to the start (as :func:`simulate` does)."""
        p = self._position(observation) if start_px is None else np.asarray(start_px, dtype=float)
        ang = outward_mu_angle(self.scenario, p) if mu_angle is None else float(mu_angle)
        x, y = p / PX_PER_UNIT
        q0 = self.seeker.initial_mode(x, y)
        self.q = tuple(int(v) for v in np.atleast_1d(q0))
        self.mu = np.array([math.cos(ang), math.sin(ang)])
        self.jumps = 0
        self.v_saturations = 0
        return self

    def _position(self, observation) -> np.ndarray:
        if observation is None or not isinstance(observation, Mapping) or "position" not in observation:
            raise ScenarioError("observation", "HybridESPolicy needs the position estimate",
                                'make the environment with observation="position" or "both"')
        p = np.asarray(observation["position"], dtype=float).reshape(-1)
        if p.shape != (2,) or not np.all(np.isfinite(p)):
            raise ScenarioError("observation.position", f"expected 2 finite numbers (px), got {p!r}",
                                "pass the environment's observation unchanged")
        return p

    # ------------------------------------------------------------------ control
    def _values(self, x: float, y: float):
        V = self._V
        vq = V(self.q, x, y)
        flips = []
        for i in range(self._M):
            qq = list(self.q)
            qq[i] = 3 - qq[i]
            flips.append(V(tuple(qq), x, y))
        return vq, flips

    def __call__(self, observation: Mapping[str, Any]) -> np.ndarray:
        if not self.q:
            self.reset(observation)
        p = self.seeker.params
        x, y = self._position(observation) / PX_PER_UNIT
        if self.seeker.hybrid:
            for _ in range(2 * self._M + 1):  # jumps until (q, p_hat) flows; bounded by the hysteresis
                vq, flips = self._values(x, y)
                if vq <= p.flow_below:
                    break
                in_C = all(vq <= p.chi * v for v in flips)
                in_D = any(vq >= (p.chi - p.lam) * v for v in flips)
                if not (in_D and (p.priority == "jump" or not in_C)):
                    break
                i = min(range(self._M), key=flips.__getitem__)
                qq = list(self.q)
                qq[i] = 3 - qq[i]
                self.q = tuple(qq)
                self.jumps += 1
        v = self._V(self.q, x, y)
        if v >= p.v_max:
            self.v_saturations += 1
        m = self._A @ self.mu
        g = 2.0 * p.k / p.a * v
        aw = p.a * p.omega
        u = np.array([aw * m[1] - g * m[0], -aw * m[0] - g * m[1]])  # a omega R m - g m, R = [[0, 1], [-1, 0]]
        self.mu = self._rot @ self.mu
        self.mu /= math.hypot(*self.mu)
        return u * PX_PER_UNIT
