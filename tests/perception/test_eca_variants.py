"""The shipped ECA variants (``perception.eca.ECA_VARIANTS``): "tracked" (labels from the errors under the closed
loop's in-gate rule) selected by name in the estimator, the loop and evaluate; its routing on harsh and clean
frames; bad names refused with the list; sweep fingerprints that tell the variants apart."""

from __future__ import annotations

import numpy as np
import pytest

from sourceseek.perception.eca import ECA_VARIANTS, EcaError, default_eca_path, eca_variant_path
from sourceseek.perception.estimators import _eca_path, detector_model_path, load_estimator

have_all = all(p.is_file() for p in (detector_model_path("yolo"), detector_model_path("rtdetr"),
                                     eca_variant_path("tracked")))
needs_models = pytest.mark.skipif(not have_all, reason="shipped models not built yet")


def test_variant_names_resolve_and_bad_names_list_the_variants(tmp_path):
    assert _eca_path(None, "shipped") == default_eca_path()
    assert _eca_path(None, "tracked").name == ECA_VARIANTS["tracked"]
    assert _eca_path(tmp_path, None) == tmp_path / "eca.onnx"
    f = tmp_path / "my_eca.onnx"
    with pytest.raises(EcaError, match="eca: .*my_eca.onnx is not a file.*shipped, tracked"):
        _eca_path(None, str(f))                               # a missing file is named, with the fix
    f.write_bytes(b"")
    assert _eca_path(None, str(f)) == f                       # a file path is a file path
    with pytest.raises(EcaError, match="shipped, tracked"):
        _eca_path(None, "trackd")


@needs_models
def test_the_tracked_eca_routes_harsh_cracked_land_to_rtdetr_and_no_clean_frame():
    from sourceseek.perception.evaluate import render_condition

    est = load_estimator("hybrid", eca_path="tracked")
    assert est.eca.path.name == "eca_tracked.onnx"
    shipped = load_estimator("hybrid")
    harsh, _ = render_condition("cracked_land", "harsh", n_frames=10, scale=2, seed=8)
    clean, _ = render_condition("cracked_land", "clean", n_frames=10, scale=2, seed=8)
    assert sum(est.estimate(im).model == "rtdetr" for im in harsh) >= 8
    assert all(est.estimate(im).model == "yolo" for im in clean)
    assert all(shipped.estimate(im).model == "yolo" for im in harsh)  # the prior-free ECA routes none


@needs_models
def test_the_loop_and_sweeps_take_the_variant():
    from sourceseek.closedloop.camera import LoopOptions
    from sourceseek.experiments.sweep_spec import models_fingerprint
    from sourceseek.world.scenario import paper_scenario

    from sourceseek.closedloop.camera import run_closed_loop

    sc = paper_scenario()
    sc = sc.replace(degrade=sc.degrade.with_text("harsh"))
    counts, ecas = {}, {}
    for eca in ("shipped", "tracked", None):
        r = run_closed_loop(sc, options=LoopOptions.from_scenario(sc, detector="hybrid", eca=eca,
                                                                  background="cracked_land"), t_final=0.3)
        counts[eca], ecas[eca] = r.summary()["frames_per_model"], (r.summary()["eca"], r.summary()["eca_file"])
    assert counts["shipped"].get("rtdetr", 0) == 0 and counts["tracked"].get("rtdetr", 0) >= 10, counts
    # the robust loop's default (in-gate score on) takes the tracked variant: the same run as naming it
    assert ecas == {"shipped": ("shipped", "eca.onnx"), "tracked": ("tracked", "eca_tracked.onnx"),
                    None: ("tracked", "eca_tracked.onnx")} and counts[None] == counts["tracked"]
    assert models_fingerprint("hybrid", None, "tracked") != models_fingerprint("hybrid", None)
    assert models_fingerprint("yolo", None, "tracked") == models_fingerprint("yolo", None)  # no ECA there


def test_the_default_eca_follows_the_loops_in_gate_score(tmp_path):
    """The hybrid's ECA by default: the tracked variant where the loop uses the in-gate score (its labels assume that
    rule), the prior-free one where it does not (the paper loop, gate or score off) and a models folder's own file
    where one is given; a named ECA always wins. Sweep runs carry the ECA they run with (ids and fingerprints)."""
    from sourceseek.closedloop.camera import LoopOptions
    from sourceseek.experiments.sweep_spec import build_spec, models_fingerprint, plan_runs

    assert LoopOptions(detector="hybrid").eca_choice == "tracked"
    assert LoopOptions(detector="hybrid", loop="paper").eca_choice is None
    assert LoopOptions(detector="hybrid", gate_score="off").eca_choice is None
    assert LoopOptions(detector="hybrid", gate_px="off").eca_choice is None
    assert LoopOptions(detector="hybrid", models_dir=str(tmp_path)).eca_choice is None
    assert LoopOptions(detector="hybrid", loop="paper", eca="tracked").eca_choice == "tracked"
    assert LoopOptions(detector="hybrid", eca="shipped").eca_choice == "shipped"
    assert LoopOptions(detector="yolo").eca_choice is None
    runs = plan_runs(build_spec({"options": {"detector": "hybrid"}, "axes": {"loop": {"values": ["robust", "paper"]}}}))
    assert [r.options.get("eca") for r in runs] == ["tracked", None]
    assert runs[0].models == models_fingerprint("hybrid", None, "tracked") != runs[1].models
