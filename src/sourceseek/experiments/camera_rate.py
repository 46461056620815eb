"""At which camera rates does the closed loop still succeed? A sweep over rate x between-frames mode.

For each camera rate (Hz; 0 = a frame every integration step) and each mode ("zoh",
"dead_reckoning") the paper's scene is run from several starts with a given position source
(default: the noisy oracle with the detectors' measured error and no dropouts, which needs no
models; any :data:`sourceseek.closedloop.camera.DETECTORS` entry works). A rate *succeeds* when
every start reaches the source without collision within the horizon.
"""

from __future__ import annotations

from dataclasses import dataclass

from ..closedloop.camera import LoopOptions, run_closed_loop
from ..world.scenario import Scenario, paper_scenario

__all__ = ["RateResult", "camera_rate_sweep", "rate_table_markdown"]

DEFAULT_RATES = (1.0, 2.0, 5.0, 10.0, 14.0, 20.0, 30.0, 50.0, 100.0, 200.0, 500.0, 1000.0, 0.0)
DEFAULT_STARTS = ((25.0, 5.0), (10.0, 30.0))


@dataclass(frozen=True)
class RateResult:
    """One (rate, mode) cell: how many starts reached, collided, the worst time to the source (s)."""

    rate_hz: float
    mode: str
    n_starts: int
    reached: int
    collided: int
    worst_time_s: float | None
    frames: int

    @property
    def success(self) -> bool:
        return self.reached == self.n_starts and self.collided == 0


def camera_rate_sweep(*, scenario: Scenario | None = None, rates=DEFAULT_RATES, modes=("zoh", "dead_reckoning"),
                      starts=DEFAULT_STARTS, detector: str = "noisy", noise_px: float = 0.2,
                      dropout_prob: float = 0.0, outlier_prob: float = 0.0, t_final: float = 60.0,
                      seed: int = 0, models_dir: str | None = None, odometry_scale: float = 1.0,
                      odometry_heading_error_deg: float = 0.0) -> list[RateResult]:
    """Run the sweep; one :class:`RateResult` per (rate, mode)."""
    sc = scenario or paper_scenario()
    out = []
    for mode in modes:
        for rate in rates:
            reached = collided = frames = 0
            worst = None
            for start in starts:
                opts = LoopOptions(detector=detector, camera_rate_hz=rate, between_frames=mode, noise_px=noise_px,
                                   dropout_prob=dropout_prob, outlier_prob=outlier_prob, seed=seed,
                                   models_dir=models_dir, odometry_scale=odometry_scale,
                                   odometry_heading_error_deg=odometry_heading_error_deg)
                s = run_closed_loop(sc, options=opts, start_px=start, t_final=t_final).summary()
                reached += bool(s["reached"])
                collided += bool(s["collided"])
                frames += int(s.get("frames", 0))
                if s["reached"]:
                    worst = max(worst or 0.0, s["time_to_source_s"])
            out.append(RateResult(float(rate), mode, len(starts), reached, collided, worst, frames))
    return out


def rate_table_markdown(results: list[RateResult]) -> str:
    """A Markdown table: rows = rates, columns = modes, cells = reached/collided/worst time."""
    modes = list(dict.fromkeys(r.mode for r in results))
    rates = list(dict.fromkeys(r.rate_hz for r in results))
    cell = {(r.rate_hz, r.mode): r for r in results}
    lines = ["| camera rate | " + " | ".join(modes) + " |", "|---|" + "---|" * len(modes)]
    for rate in rates:
        row = [("every step" if rate == 0 else f"{rate:g} Hz")]
        for m in modes:
            r = cell[(rate, m)]
            t = "" if r.worst_time_s is None else f", worst {r.worst_time_s:.1f} s"
            row.append(f"{'OK' if r.success else 'FAIL'} ({r.reached}/{r.n_starts} reached, {r.collided} collided{t})")
        lines.append("| " + " | ".join(row) + " |")
    return "\n".join(lines)
