"""Fig. 4 under a camera-condition schedule: only ``reproduce``'s schedule section (every position source, robust
loop, 50 Hz), into OUT, without the rest of reproduce (benchmarks/RESULTS.md, "closed loop, session 6").

    python benchmarks/fig4_schedule.py OUT BACKGROUND MODELS_DIR|shipped "clean;6s=harsh;12s=clean"
"""
import json, os, sys, time
from pathlib import Path
from sourceseek.experiments.reproduce import ReproduceConfig, plan_jobs, _dispatch, _schedule_section, _summary
from sourceseek.experiments.report import Report
from sourceseek.experiments.runner import run_jobs

out, bg, models, sched = Path(sys.argv[1]), sys.argv[2], (sys.argv[3] if sys.argv[3] != "shipped" else None), sys.argv[4]
cfg = ReproduceConfig(backgrounds=(bg,), schedule=sched, models_dir=models, loops=("robust",), workers=2,
                      animations=False, saddle_comparison=False, random_starts=0, degraded_loops=(), priorities=("flow",))
_, loops = plan_jobs(cfg)
jobs = [j for j in loops if j.name.startswith("schedule__")]
print("load before", os.getloadavg(), time.strftime("%H:%M:%S"), flush=True)
t0 = time.perf_counter()
outs = run_jobs(_dispatch, jobs, out / "runs", workers=2, on_outcome=lambda o: print(o.name, o.status, f"{o.wall_s:.1f}s", os.getloadavg(), flush=True))
print("wall", time.perf_counter() - t0, "load after", os.getloadavg(), flush=True)
rep = Report("Fig. 4 under a camera-condition schedule")
_schedule_section(rep, out, cfg, jobs)
rep.write(out)
for j in jobs:
    s = _summary(out, j.name)
    if s:
        print(j.detector, s["reached"], s["collided"], s["time_to_source_s"], s["frames"], s["frames_without_estimate"],
              s["mean_ms_per_frame"], s["wall_time_s"],
              [(g["text"], g["frames"], g["frames_per_model"], g["frames_without_estimate"]) for g in s["segments"]])
