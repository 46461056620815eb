"""ECA labels from tracked errors (``OracleRule.tracked_score``): each detector's error under the closed loop's
in-gate rule with a prior near the truth, as Table 1's tracked block measures it."""

from __future__ import annotations

import os

import numpy as np
import pytest
from typer.testing import CliRunner

from sourceseek.perception.eca import EcaError
from sourceseek.perception.eca_training import OracleRule, detector_positions
from sourceseek.perception.estimators import detector_model_path
from sourceseek.perception.evaluate import render_condition

MODELS_DIR = os.environ.get("SOURCESEEK_TEST_MODELS_DIR") or None


@pytest.mark.parametrize("kw,field", [(dict(tracked_score=0.0), "tracked_score"),
                                      (dict(tracked_score=1.2), "tracked_score"),
                                      (dict(tracked_score="x"), "tracked_score"),
                                      (dict(tracked_score=0.3, tracked_prior_px=-1.0), "tracked_prior_px")])
def test_bad_tracked_label_options_are_refused(kw, field):
    with pytest.raises(EcaError, match=f"OracleRule.{field}.*Fix"):
        OracleRule(**kw)


def test_the_rule_says_when_its_errors_are_tracked():
    assert OracleRule().tracked(np.zeros((3, 2)), 0) is None
    assert "in-gate" not in OracleRule(extra_ms=5.0).describe()
    r = OracleRule(extra_ms=5.0, tracked_score="0.5", tracked_prior_px=0.5)
    assert r.tracked_score == 0.5 and "in-gate score 0.5 x each detector's calibrated threshold" in r.describe()
    assert "N(0, 0.5^2" in r.describe()
    truth = np.tile([[40.0, 20.0]], (500, 1))
    priors, radius, score, relative = r.tracked(truth, 3)
    assert radius == 4.0 and score == 0.5 and relative and np.array_equal(priors, r.tracked(truth, 3)[0])
    assert OracleRule(tracked_score=0.3, tracked_relative=False).tracked(truth, 3)[3] is False
    assert np.std(priors - truth) == pytest.approx(0.5, abs=0.05)


def test_cli_tracked_label_flags_are_checked(tmp_path):
    from sourceseek.cli import app

    r = CliRunner().invoke(app, ["train", "yolo", "--data", str(tmp_path), "--out", str(tmp_path / "y"),
                                 "--tracked-score", "0.3"])
    assert r.exit_code != 0 and "--tracked-score" in r.output and "eca only" in r.output
    r = CliRunner().invoke(app, ["train", "eca", "--out", str(tmp_path / "e"), "--tracked-prior-px", "2"])
    assert r.exit_code != 0 and "--tracked-score" in r.output
    r = CliRunner().invoke(app, ["train", "eca", "--out", str(tmp_path / "e"), "--tracked-score", "3"])
    assert r.exit_code != 0 and "tracked_score" in r.output
    assert not (tmp_path / "e").exists()


@pytest.mark.skipif(not all(detector_model_path(k, MODELS_DIR).is_file() for k in ("yolo", "rtdetr")),
                    reason="shipped detectors not built yet")
def test_tracked_labelling_positions_follow_the_in_gate_rule():
    """On harsh frames, with the prior at the truth: the tracked positions keep every prior-free estimate within
    the gate, add in-gate boxes on frames RT-DETR missed, and none lies outside the gate; the ms are estimate()'s."""
    frames, truth = render_condition("ocean1", "harsh", n_frames=8, scale=2, seed=4321)
    free, ms_free = detector_positions("rtdetr", frames, models_dir=MODELS_DIR, with_ms=True)
    trk, ms_trk = detector_positions("rtdetr", frames, models_dir=MODELS_DIR, with_ms=True,
                                     tracked=(truth, 4.0, 0.5, True))
    hit_free, hit_trk = np.isfinite(free).all(1), np.isfinite(trk).all(1)
    inside = hit_free & (np.hypot(*(free - truth).T) <= 4.0)
    assert np.array_equal(trk[inside], free[inside])
    assert (hit_trk & ~hit_free).sum() >= 2
    assert (np.hypot(*(trk[hit_trk] - truth[hit_trk]).T) <= 4.0).all()
    assert ms_trk.shape == ms_free.shape and (ms_trk > 0).all()


@pytest.mark.slow
def test_smoke_train_with_tracked_labels_caches_them_apart(tmp_path):
    """Tracked labels are recorded in labels.npz and the model's rule; a prior-free rerun in the same folder does
    not reuse them (and a tracked rerun does)."""
    pytest.importorskip("torch")
    pytest.importorskip("onnx")
    import json

    from sourceseek.perception.eca_training import train_eca

    kw = dict(out=tmp_path, n_frames=24, epochs=1, batch_size=8, max_steps=1, backgrounds=["ocean1"],
              models_dir=MODELS_DIR, progress=False)
    logs: list[str] = []
    rule = OracleRule(tracked_score=0.5, min_condition_frames=2)
    res = train_eca(**kw, rule=rule, log=logs.append)
    assert res.metrics["rule"]["tracked_score"] == 0.5 and "in-gate score 0.5" in res.card_path.read_text()
    key = json.loads(str(np.load(tmp_path / "labels.npz")["tracked"]))
    assert key[:3] == [0.5, 1.0, 4.0] and key[4] is True
    logs.clear()
    train_eca(**kw, rule=OracleRule(min_condition_frames=2), log=logs.append)
    assert not any("resume: detector estimates" in m for m in logs)
    assert str(np.load(tmp_path / "labels.npz")["tracked"]) == "null"
