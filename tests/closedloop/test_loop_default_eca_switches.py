"""The paper's adaptive perception in the default loop (session 10): under a camera that turns harsh along the path on
cracked land, the robust loop's hybrid (the in-gate score on, hence the tracked ECA) runs YOLOv10 on the clean
segments and RT-DETR on the harsh one, as the paper's Fig. 4 colours its path; the prior-free ECA (``eca="shipped"``)
keeps YOLOv10 throughout, which is what the default loop did before."""

from __future__ import annotations

import pytest

from sourceseek.closedloop.camera import LoopOptions, run_closed_loop
from sourceseek.perception.eca import eca_variant_path
from sourceseek.perception.estimators import detector_model_path
from sourceseek.world.scenario import paper_scenario

have = all(p.is_file() for p in (detector_model_path("yolo"), detector_model_path("rtdetr"),
                                 eca_variant_path("tracked"), eca_variant_path("shipped")))


@pytest.mark.skipif(not have, reason="shipped models not built yet")
def test_the_default_loops_hybrid_switches_to_rtdetr_where_the_camera_turns_harsh():
    sc = paper_scenario()
    sc = sc.replace(degrade=sc.degrade.with_text("clean;0.6s=harsh;1.2s=clean"))
    shares = {}
    for eca in (None, "shipped"):
        r = run_closed_loop(sc, options=LoopOptions.from_scenario(sc, detector="hybrid", background="cracked_land",
                                                                  eca=eca), t_final=1.8)
        s = r.summary()
        shares[eca] = [seg["rtdetr_share"] for seg in s["segments"]]
        if eca is None:
            assert s["eca"] == "tracked" and s["loop"]["gate_score"] == 0.5
    clean1, harsh, clean2 = shares[None]
    assert clean1 == 0.0 and clean2 == 0.0, shares          # YOLOv10 where the camera is clean
    assert harsh is not None and harsh >= 0.9, shares       # RT-DETR where it is harsh
    assert all(v in (0.0, None) for v in shares["shipped"]), shares  # the prior-free ECA never switches here
