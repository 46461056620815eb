"""Camera-rate study: at which frame rates does the paper's scene still succeed, per between-frames mode?

    python benchmarks/bench_camera_rate.py                      # noisy oracle (0.2 px), no models needed
    python benchmarks/bench_camera_rate.py --detector hybrid    # shipped models in the loop (slower)

Prints a Markdown table (rows: rates; columns: zero-order hold, dead reckoning) and the wall time.
"""

from __future__ import annotations

import argparse
import time

from sourceseek.experiments.camera_rate import DEFAULT_RATES, camera_rate_sweep, rate_table_markdown


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--detector", default="noisy")
    ap.add_argument("--noise-px", type=float, default=0.2)
    ap.add_argument("--rates", default=",".join(f"{r:g}" for r in DEFAULT_RATES))
    ap.add_argument("--t-final", type=float, default=60.0)
    ap.add_argument("--modes", default="zoh,dead_reckoning")
    ap.add_argument("--starts", default="25,5;10,30", help='"x,y;x,y" in px')
    ap.add_argument("--models-dir", default=None)
    ap.add_argument("--odometry-scale", type=float, default=1.0)
    ap.add_argument("--odometry-heading-error-deg", type=float, default=0.0)
    a = ap.parse_args()
    rates = [float(r) for r in a.rates.split(",")]
    t0 = time.perf_counter()
    starts = [tuple(float(v) for v in s.split(",")) for s in a.starts.split(";")]
    res = camera_rate_sweep(rates=rates, detector=a.detector, noise_px=a.noise_px, t_final=a.t_final,
                            modes=tuple(a.modes.split(",")), starts=starts, models_dir=a.models_dir,
                            odometry_scale=a.odometry_scale, odometry_heading_error_deg=a.odometry_heading_error_deg)
    print(f"detector={a.detector} noise_px={a.noise_px} (noisy only) starts={starts} horizon={a.t_final:g} s "
          f"odometry scale {a.odometry_scale:g}, heading error {a.odometry_heading_error_deg:g} deg")
    print(rate_table_markdown(res))
    print(f"wall {time.perf_counter() - t0:.1f} s")


if __name__ == "__main__":
    main()
