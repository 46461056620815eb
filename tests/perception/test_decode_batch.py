"""YOLOv10's dense-head decoding for a whole batch (``OnnxDetector.decode_dense_batch``, the fast sweep loop's
path) gives, frame by frame, the boxes, scores, classes and off-map counts of the per-frame reference
(``OnnxDetector._decode_dense``) to the last bit: on the shipped model's outputs for ROI crops and full frames,
and on synthetic outputs that reach the corners (several boxes kept by NMS, fusions of 8 or more boxes, ties,
zero-area and non-finite boxes, two classes, box fusion off)."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from sourceseek.perception.detectors import load_detector


FALLBACK: list[int] = []  # frames each batched call decoded with the per-frame reference


@pytest.fixture(scope="module")
def yolo():
    return load_detector("yolo")


def _reference(det, outs, offsets=None):
    res = []
    for i, o in enumerate(outs):
        o = o.astype(np.float64, copy=True)
        if offsets is not None:
            o[0] += offsets[i][0]
            o[1] += offsets[i][1]
        try:
            res.append(type(det)._decode_dense(det, o))
        except ValueError as exc:  # Detections refuses a non-finite or inverted box
            res.append(exc)
    return res


def _assert_same(det, outs, offsets=None):
    ref = _reference(det, outs, offsets)
    if any(isinstance(r, Exception) for r in ref):
        with pytest.raises(ValueError):
            det.decode_dense_batch(outs, offsets)
        ok = [i for i, r in enumerate(ref) if not isinstance(r, Exception)]
        if not ok:
            return 0
        outs = outs[ok]
        offsets = None if offsets is None else [offsets[i] for i in ok]
        ref = [ref[i] for i in ok]
    calls = []
    det._decode_dense = lambda o: calls.append(1) or type(det)._decode_dense(det, o)  # count the frames it hands back
    try:
        got = det.decode_dense_batch(outs, offsets)
    finally:
        del det._decode_dense
    FALLBACK.append(len(calls))
    assert len(got) == len(ref)
    boxes = 0
    for (dr, nr), (dg, ng) in zip(ref, got):
        assert ng == nr
        for f in ("xyxy", "confidence", "class_id"):
            a, b = getattr(dr, f), getattr(dg, f)
            assert a.dtype == b.dtype and a.shape == b.shape and not b.flags.writeable, f
            np.testing.assert_array_equal(b, a, err_msg=f)
        boxes += len(dr)
    return boxes


def test_batched_decode_of_the_shipped_model_is_the_per_frame_decode(yolo):
    from sourceseek.experiments.sweep_fast import ROI_SIZES, RoiDetector
    from sourceseek.world import Camera
    from sourceseek.world.scenario import paper_scenario

    rng = np.random.default_rng(4)
    boxes = 0
    for bg, occ in (("grassland", False), ("ocean1", True), ("cracked_land", False)):
        sc = paper_scenario()
        cam = Camera.from_scenario(replace(sc, world=replace(sc.world, background=bg, occlusion=occ)), scale=2, seed=2)
        P = np.column_stack([rng.uniform(0, 100, 48), rng.uniform(0, 60, 48)])  # to the edges: off-map boxes too
        ims = np.stack([cam.render(p, i) for i, p in enumerate(P)])
        for side, align in ROI_SIZES.items():
            roi = RoiDetector(yolo, crop_hw=(side, side), align=align)
            origins = [roi._origin(p + rng.normal(0, 2.0, 2)) for p in P]
            x = np.ascontiguousarray(roi.crops_batch(ims, origins).transpose(0, 3, 1, 2)) * np.float32(1 / 255)
            out = yolo._run(x)
            boxes += _assert_same(yolo, out, [(c0, r0) for r0, c0 in origins])
        boxes += _assert_same(yolo, yolo._run(yolo.geometry.to_input(ims[:16])))  # full frames, float32 output
    assert boxes > 200


def _synthetic(rng, B, A, nc=1, spread=2.0, dtype=np.float64):
    out = np.empty((B, 4 + nc, A), dtype=dtype)
    out[:, :2] = rng.uniform(4, 28, (B, 2, 1)) + rng.normal(0, spread, (B, 2, A))
    out[:, 2:4] = rng.uniform(0.5, 9.0, (B, 2, A))
    out[:, 4:] = rng.uniform(0, 1, (B, nc, A)) ** rng.uniform(0.3, 3.0)
    return out


@pytest.mark.filterwarnings("ignore::RuntimeWarning")  # the reference's arithmetic on NaN / inf boxes
def test_batched_decode_reaches_the_corners_of_the_per_frame_decode(yolo):
    rng = np.random.default_rng(7)
    kept = set()
    FALLBACK.clear()
    for trial in range(120):
        A = int(rng.integers(1, 90))
        nc = 1 if trial % 4 else 2
        out = _synthetic(rng, 12, A, nc, spread=(0.3, 1.5, 4.0)[trial % 3],
                         dtype=np.float32 if trial % 5 == 0 else np.float64)
        if trial % 7 == 0:  # ties: equal scores across anchors
            out[:, 4, : A // 2] = 0.9
        if trial % 6 == 0:  # zero-area boxes
            out[:, 2, :: 3] = 0.0
        _assert_same(yolo, out, rng.integers(0, 96, (12, 2)).tolist() if trial % 2 else None)
        kept |= {len(r[0]) for r in _reference(yolo, out) if not isinstance(r, Exception)}
    assert {0, 1, 2, 3} <= kept  # frames without a box and with several boxes kept by NMS
    # fusions of 8 or more boxes (numpy's pairwise sum) go to the per-frame path; most frames do not
    assert 0 < sum(FALLBACK) < 0.5 * 12 * len(FALLBACK)
    for bad in (np.nan, np.inf, -np.inf):  # a non-finite score or box: dropped, or refused as the reference does
        for row in (0, 2, 4):
            out = _synthetic(rng, 8, 30, spread=0.5)
            out[3, row, :5] = bad
            _assert_same(yolo, out)
    off = replace_fusion(yolo, False)
    for trial in range(20):
        _assert_same(off, _synthetic(rng, 10, int(rng.integers(1, 60))))


def replace_fusion(det, on: bool):
    import copy

    d = copy.copy(det)
    d.box_fusion = on
    return d


def test_batched_decode_checks_the_output_shape(yolo):
    from sourceseek.perception.detectors import ModelFileError

    with pytest.raises(ModelFileError, match="4 \\+ nc"):
        yolo.decode_dense_batch(np.zeros((2, 3, 10)))


def test_detect_batch_is_the_whole_batch_resize_and_per_frame_decode(yolo):
    """OnnxDetector.detect_batch (resized in chunks of PRE_CHUNK frames, decoded by decode_dense_batch) gives the
    boxes of the whole batch resized at once and decoded frame by frame, exactly."""
    from sourceseek.perception.detectors import PRE_CHUNK
    from sourceseek.world import Camera
    from sourceseek.world.scenario import paper_scenario

    cam = Camera.from_scenario(paper_scenario(), scale=2, seed=9)
    rng = np.random.default_rng(9)
    ims = np.stack([cam.render((rng.uniform(0, 100), rng.uniform(0, 60)), i) for i in range(2 * PRE_CHUNK + 3)])
    x = yolo.geometry.to_input(ims)
    np.testing.assert_array_equal(
        np.concatenate([yolo.geometry.to_input(ims[k:k + PRE_CHUNK]) for k in range(0, len(ims), PRE_CHUNK)]), x)
    ref = [yolo._decode(o) for o in yolo._run(x)]
    got = yolo.detect_batch(ims)
    assert sum(len(d) for d, _ in ref) >= len(ims) - 2
    for (d, n), r in zip(ref, got):
        assert r.n_off_map == n
        np.testing.assert_array_equal(r.detections.xyxy, d.xyxy)
        np.testing.assert_array_equal(r.detections.confidence, d.confidence)
