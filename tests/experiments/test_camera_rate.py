"""The camera-rate study: bisection per mode, and a reduced study with the noisy oracle."""

from __future__ import annotations

import math

import pytest

from sourceseek.experiments.camera_rate import (DEFAULT_LADDER, RateMode, _Search, camera_rate_study,
                                                default_modes, plot_success_vs_rate, rate_table_markdown)


@pytest.mark.parametrize("true_threshold", [0.5, 7.0, 20.0, 100.0, 1000.0])
def test_bisection_finds_the_lowest_succeeding_rung(true_threshold):
    s = _Search(DEFAULT_LADDER, full=False)
    calls = 0
    while (i := s.next_index()) is not None:
        calls += 1
        s.record(i, DEFAULT_LADDER[i] >= true_threshold)
    thr, at_or_below, monotone = s.threshold()
    expect = next((r for r in DEFAULT_LADDER if r >= true_threshold), None)
    assert thr == expect and monotone
    assert at_or_below == (expect == DEFAULT_LADDER[0])
    assert calls <= 2 + math.ceil(math.log2(len(DEFAULT_LADDER)))


def test_full_grid_flags_a_non_monotone_mode():
    s = _Search((1.0, 2.0, 5.0, 10.0), full=True)
    outcome = {0: False, 1: True, 2: False, 3: True}
    while (i := s.next_index()) is not None:
        s.record(i, outcome[i])
    assert s.threshold() == (10.0, False, False)


def test_default_modes_cover_both_loops_and_both_latencies():
    names = {m.name for m in default_modes()}
    assert len(names) == 14
    assert "paper / RT-DETR / 40.52 ms latency" in names and "robust / noisy oracle / measured latency" in names


@pytest.mark.slow
def test_reduced_study_paper_loop_needs_a_faster_camera_than_the_robust_loop(tmp_path):
    modes = [RateMode("paper", "noisy"), RateMode("robust", "noisy")]
    cache = tmp_path / "rungs.jsonl"
    res = camera_rate_study(modes=modes, ladder=(1.0, 50.0), starts=((25.0, 5.0),), workers=1, t_final=45.0,
                            full_grid=lambda m: False, cache=cache)
    paper, robust = res
    # dead reckoning carries the robust loop across a second without frames; a held estimate does not
    assert robust.at_or_below and robust.threshold_hz == 1.0 and [p.rate_hz for p in robust.points] == [1.0]
    assert not paper.points[0].success and paper.points[0].rate_hz == 1.0
    assert paper.threshold_hz in (None, 50.0)
    md = rate_table_markdown(res)
    assert "paper | noisy oracle" in md and "<= 1 Hz" in md
    assert plot_success_vs_rate(res, tmp_path / "f.png").stat().st_size > 0
    # every finished rung was appended; a rerun takes them from the cache (same points, nothing appended)
    lines = cache.read_text().splitlines()
    assert len(lines) == sum(len(r.points) for r in res)
    again = camera_rate_study(modes=modes, ladder=(1.0, 50.0), starts=((25.0, 5.0),), workers=1, t_final=45.0,
                              full_grid=lambda m: False, cache=cache)
    assert [r.points for r in again] == [r.points for r in res]
    assert cache.read_text().splitlines() == lines


def test_fail_fast_stops_a_failing_rung_at_its_first_failure():
    # paper loop, noisy oracle, 1 Hz: a held estimate for a whole second fails from every start
    res = camera_rate_study(modes=[RateMode("paper", "noisy")], ladder=(1.0,), workers=1, t_final=20.0,
                            starts=((25.0, 5.0), (8.0, 30.0), (60.0, 50.0)), full_grid=lambda m: False)
    (pt,) = res[0].points
    assert not pt.success and pt.n_starts == 1 and res[0].threshold_hz is None


def test_a_cached_rung_that_stopped_early_is_not_reused_by_a_study_that_runs_every_start(tmp_path):
    # the cache gave a fail-fast rung (1 of 3 starts run) to a later study without fail-fast, which then reported
    # that rung as 0 of 1 reached instead of running the other two starts
    cache = tmp_path / "rungs.jsonl"
    kw = dict(modes=[RateMode("paper", "noisy")], ladder=(1.0,), workers=1, t_final=20.0, cache=cache,
              starts=((25.0, 5.0), (8.0, 30.0), (60.0, 50.0)), full_grid=lambda m: False)
    assert camera_rate_study(**kw)[0].points[0].n_starts == 1
    assert camera_rate_study(**kw)[0].points[0].n_starts == 1  # a fail-fast study takes it from the cache
    (pt,) = camera_rate_study(**kw, fail_fast=False)[0].points
    assert pt.n_starts == 3 and not pt.success
    lines = cache.read_text().splitlines()
    assert len(lines) == 2  # the rung with every start is stored too, and serves every later study
    assert camera_rate_study(**{**kw, "full_grid": lambda m: True})[0].points[0] == pt
    assert camera_rate_study(**kw)[0].points[0] == pt and cache.read_text().splitlines() == lines
