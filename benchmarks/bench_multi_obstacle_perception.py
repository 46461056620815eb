"""Do more rocks confuse the detectors? Hybrid estimator (ECA + shipped ONNX models) on 300 fresh grassland frames at
free positions, paper scene vs examples/three_obstacles.toml (issue 12). Run from the repository root:

    PYTHONPATH=src python benchmarks/bench_multi_obstacle_perception.py
"""
import numpy as np
from sourceseek.perception import load_estimator
from sourceseek.world import Camera
from sourceseek.world.sampling import free_map_positions
from sourceseek.world.scenario import load_scenario, paper_scenario
est = load_estimator("hybrid")
for name, sc in (("paper", paper_scenario()), ("three_obstacles", load_scenario("examples/three_obstacles.toml"))):
    cam = Camera(sc, background="grassland", scale=est.render_scale, seed=4)
    P = free_map_positions(sc, 300, np.random.default_rng(11))
    near = P[sc.clearance_px(P) < 12]
    errs, errs_near, miss = [], [], 0
    for i, p in enumerate(P):
        r = est.estimate(cam.render(p, i))
        if r.position_px is None:
            miss += 1; continue
        e = float(np.hypot(*(np.asarray(r.position_px) - p)))
        errs.append(e)
        if sc.clearance_px(p)[0] < 12: errs_near.append(e)
    errs = np.array(errs); en = np.array(errs_near)
    print(name, "n", len(P), "miss", miss, "rmse", round(float(np.sqrt(np.mean(errs**2))),3), "max", round(errs.max(),3),
          "near rocks n", en.size, "rmse", round(float(np.sqrt(np.mean(en**2))),3), ">2px", int((errs>2).sum()))
