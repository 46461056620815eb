"""Time-varying camera conditions: a schedule of camera models along a run.

A :class:`CameraSchedule` is a sequence of segments (start time in seconds, camera-model text as
in :func:`~sourceseek.world.camera_model.parse_degrade`); segment i is active for
``start_i <= t < start_{i+1}`` (the last one to the end of the run), the first starts at 0 s.
A frame taken at t (the time the shutter closes and the loop takes the frame) renders with the
segment active at t, as a camera with that segment's model alone would render it (same seed, same
frame index): the schedule only picks, per frame, which camera renders. Everything stays a pure
function of (seed, frame index, t).

Text form (CLI ``--degrade``): segments separated by ``;``, each but the first ``TIME=TEXT``
with TIME in seconds and with a unit (``8s``, ``8.5s``, ``500ms``); the first may leave its time
out (it starts at 0 s), e.g. ``clean;8s=harsh;16s=clean`` or ``mild;6s=harsh,jpeg=30;12s=clean``.
Each segment's items apply **on top of the previous segment** (as items apply left to right in
one text); a preset (``clean``, ``mild``, ``harsh``) starts afresh. The first segment applies on
top of the base camera (the scenario's ``[degrade]`` table, for ``--degrade``).

A **ramp** ``T0..T1=TEXT`` (``clean;6s..8s=harsh;14s=clean``) moves the camera from the previous
segment's to TEXT's in :data:`RAMP_STEPS` equal steps between T0 and T1 (:func:`blend_models`: every level
linear, the noise linear in 1/SNR; bubbles and a second texture switch half way): each step is a
segment of its own (named ``harsh 3/8``), the last one, at T1, the full TEXT camera.

Scenario form: the ``[degrade]`` table is the camera from 0 s and its ``schedule`` key holds the
later segments, ``schedule = "8s=harsh;16s=clean"`` (start times > 0). The camera that renders a
schedule is :class:`sourceseek.world.scheduled_camera.ScheduledCamera`.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..errors import ConfigError
from .camera_model import CameraModel, parse_degrade
from .disturbances import is_whole_number

__all__ = ["ScheduleError", "ScheduleSegment", "CameraSchedule", "parse_schedule", "is_schedule_text",
           "blend_models", "MAX_SEGMENTS", "RAMP_STEPS"]

MAX_SEGMENTS = 1000

_EXAMPLE = "clean;8s=harsh;16s=clean"
_TIME_RE = re.compile(r"\s*([-+]?(?:[0-9]*\.?[0-9]+(?:e[-+]?[0-9]+)?|inf|nan))\s*(s|ms|min)?\s*", re.IGNORECASE)


class ScheduleError(ConfigError):
    """A camera-condition schedule that cannot be used (bad time, order, or segment text)."""


def _split_time(raw: str) -> tuple[str | None, str]:
    """(time text or None, camera-model text) of one segment: a leading ``TIME=`` (or a ramp's
    ``TIME..TIME=``) when the part before the first ``=`` reads as a number (with or without a unit)."""
    if "=" in raw:
        head, rest = raw.split("=", 1)
        if _TIME_RE.fullmatch(head) or _ramp_parts(head) is not None:
            return head.strip(), rest
    return None, raw


def _ramp_parts(head: str) -> tuple[str, str] | None:
    if ".." not in head:
        return None
    a, b = head.split("..", 1)
    return (a.strip(), b.strip()) if _TIME_RE.fullmatch(a) and _TIME_RE.fullmatch(b) else None


def _time_s(fld: str, text: str, seg: str) -> float:
    m = _TIME_RE.fullmatch(text)
    if m is None:  # pragma: no cover - _split_time only hands over matching text
        raise ScheduleError(fld, f"cannot read the start time {text!r} of segment {seg!r}", "write e.g. 8s or 500ms")
    num, unit = m.group(1), m.group(2)
    if unit is None:
        raise ScheduleError(fld, f"the start time {text!r} of segment {seg!r} has no unit",
                            f"write it with a unit, e.g. {num}s=...")
    v = float(num) * {"s": 1.0, "ms": 1e-3, "min": 60.0}[unit.lower()]
    if not math.isfinite(v):
        raise ScheduleError(fld, f"the start time {text!r} of segment {seg!r} is not finite",
                            "give a start time in seconds, e.g. 8s")
    if v < 0:
        raise ScheduleError(fld, f"the start time {text!r} of segment {seg!r} is negative",
                            "start times are seconds from the start of the run, >= 0 (the first segment at 0s)")
    return v


def _fmt_s(v: float) -> str:
    return f"{v:.9g}s"


def is_schedule_text(text: Any) -> bool:
    """Whether ``text`` is a schedule (``;``-separated segments, or one timed segment such as
    ``0s=harsh``) rather than one camera model."""
    if not isinstance(text, str):
        return False
    return ";" in text or _split_time(text.strip())[0] is not None


@dataclass(frozen=True)
class ScheduleSegment:
    """One segment: active from ``start_s`` (s) to the next segment's start; ``text`` is the
    segment's text as written (applied on top of the previous segment; a ramp's steps carry their
    model's canonical text), ``model`` the camera model it gives, ``name`` a display name (a ramp's
    steps: ``harsh 3/8``; None: the text)."""

    start_s: float
    text: str
    model: CameraModel
    name: str | None = None

    @property
    def label(self) -> str:
        """A short name of the segment's camera: its text as written (``clean``, ``harsh``)."""
        return self.name or self.text.strip() or "clean"


def _lerp(a: float, b: float, w: float) -> float:
    return a + (b - a) * w


def blend_models(a: CameraModel, b: CameraModel, w: float) -> CameraModel:
    """The camera a fraction ``w`` (0..1) of the way from ``a`` to ``b``: every level linear in ``w``
    (sensor noise linear in the noise std 1/SNR, off = 0; JPEG quality from 100 where one side is off);
    what has no level (the occlusion bubbles, the second texture, the motion blur's default speed) switches
    at ``w`` = 0.5. ``w`` = 0 gives ``a``, 1 gives ``b``."""
    from dataclasses import replace as rep

    if w <= 0.0:
        return a
    if w >= 1.0:
        return b
    late = w >= 0.5

    def std(snr):
        return 0.0 if snr == 0 else 1.0 / snr

    s_std = _lerp(std(a.noise.snr), std(b.noise.snr), w)
    if a.jpeg.quality is None and b.jpeg.quality is None:
        q = None
    else:
        q = int(round(_lerp(a.jpeg.quality or 100, b.jpeg.quality or 100, w)))
    return rep(
        a,
        motion_blur=rep(a.motion_blur, exposure_s=_lerp(a.motion_blur.exposure_s, b.motion_blur.exposure_s, w),
                        speed_px_s=(b if late else a).motion_blur.speed_px_s),
        defocus=rep(a.defocus, radius_px=_lerp(a.defocus.radius_px, b.defocus.radius_px, w)),
        noise=rep(a.noise, snr=0.0 if s_std == 0 else 1.0 / s_std,
                  read_fraction=_lerp(a.noise.read_fraction, b.noise.read_fraction, w),
                  reference_level=_lerp(a.noise.reference_level, b.noise.reference_level, w)),
        lighting=rep(a.lighting, light=_lerp(a.lighting.light, b.lighting.light, w),
                     contrast=_lerp(a.lighting.contrast, b.lighting.contrast, w)),
        haze=rep(a.haze, density=_lerp(a.haze.density, b.haze.density, w),
                 airlight=tuple(_lerp(x, y, w) for x, y in zip(a.haze.airlight, b.haze.airlight))),
        glare=rep(a.glare, strength=_lerp(a.glare.strength, b.glare.strength, w),
                  width_frac=_lerp(a.glare.width_frac, b.glare.width_frac, w)),
        jpeg=rep(a.jpeg, quality=q),
        occlusion=(b if late else a).occlusion,
        regions=rep(a.regions, shadow=_lerp(a.regions.shadow, b.regions.shadow, w),
                    haze_band=_lerp(a.regions.haze_band, b.regions.haze_band, w),
                    texture=(b if late else a).regions.texture,
                    edge_px=_lerp(a.regions.edge_px, b.regions.edge_px, w)))


def _canonical(model: CameraModel) -> str:
    body = model.to_text()
    return "clean" if body == "clean" else f"clean,{body}"


@dataclass(frozen=True)
class CameraSchedule:
    """Camera models in time (see the module doc). ``segments`` sorted by strictly increasing
    ``start_s``, the first at 0 s. Build with :func:`parse_schedule`."""

    segments: tuple[ScheduleSegment, ...]

    def __post_init__(self):
        segs = tuple(self.segments)
        if not segs:
            raise ScheduleError("degrade.schedule", "no segments", f"write e.g. {_EXAMPLE}")
        if segs[0].start_s != 0.0:
            raise ScheduleError("degrade.schedule[0].start_s", f"the first segment starts at {segs[0].start_s:g} s",
                                "start the first segment at 0s (or leave its time out)")
        for i in range(1, len(segs)):
            if not segs[i].start_s > segs[i - 1].start_s:
                raise ScheduleError(f"degrade.schedule[{i}].start_s",
                                    f"segment {i} starts at {segs[i].start_s:g} s, not after segment {i - 1}'s "
                                    f"{segs[i - 1].start_s:g} s",
                                    f"list the segments in time order with increasing start times, e.g. {_EXAMPLE}")
        object.__setattr__(self, "segments", segs)

    def __len__(self) -> int:
        return len(self.segments)

    @property
    def starts_s(self) -> np.ndarray:
        """Start times (s), one per segment."""
        return np.array([s.start_s for s in self.segments], dtype=float)

    @property
    def boundaries_s(self) -> tuple[float, ...]:
        """The times (s) where a segment ends and the next begins."""
        return tuple(s.start_s for s in self.segments[1:])

    def index_at(self, t):
        """The index of the segment active at ``t`` (s; a number or an array): the last segment whose
        start is <= t (a boundary belongs to the segment it starts). Times before 0 are in segment 0."""
        idx = np.searchsorted(self.starts_s, np.asarray(t, dtype=float), side="right") - 1
        idx = np.maximum(idx, 0)
        return int(idx) if np.ndim(idx) == 0 else idx.astype(np.int64)

    def model_at(self, t: float) -> CameraModel:
        """The camera model active at ``t`` (s)."""
        return self.segments[self.index_at(t)].model

    @property
    def max_label_delay_s(self) -> float:
        """The largest half exposure of any segment (s)."""
        return max(s.model.label_delay_s for s in self.segments)

    def to_text(self) -> str:
        """Canonical text: every segment as a full camera (``clean,ITEMS``), so it parses back to equal
        models whatever the base."""
        parts = []
        for i, s in enumerate(self.segments):
            body = _canonical(s.model)
            parts.append(body if i == 0 else f"{_fmt_s(s.start_s)}={body}")
        return ";".join(parts)

    def describe(self) -> list[dict[str, Any]]:
        """JSON-ready segments: index, start and end (s; None for the last), text as written, canonical model."""
        out = []
        for i, s in enumerate(self.segments):
            end = self.segments[i + 1].start_s if i + 1 < len(self.segments) else None
            out.append({"segment": i, "start_s": s.start_s, "end_s": end, "text": s.label,
                        "camera_model": s.model.to_text()})
        return out


RAMP_STEPS = 8
"""Steps of a ramp ``T0..T1=CAMERA``: the camera moves from the previous segment's to CAMERA in this many
equal steps, at T0 + k (T1 - T0) / RAMP_STEPS, k = 1..RAMP_STEPS (:func:`blend_models`, weight k / RAMP_STEPS)."""


def parse_schedule(text: str, *, base: CameraModel | None = None, field_name: str = "degrade",
                   first: CameraModel | None = None, ramp_steps: int = RAMP_STEPS) -> CameraSchedule:
    """Parse ``"clean;8s=harsh;16s=clean"`` into a :class:`CameraSchedule` (see the module doc).
    ``base``: the camera the first segment applies on top of (default the identity). ``first``:
    the text holds only the segments after a first one, which is ``first`` from 0 s (the
    scenario's ``[degrade]`` table); their start times must then be > 0. Errors name
    ``FIELD.schedule[i].start_s`` or ``FIELD.schedule[i].ITEM`` (i: the segment's index in the text)."""
    if not isinstance(text, str) or not text.strip():
        raise ScheduleError(f"{field_name}.schedule", f"expected schedule text such as {_EXAMPLE!r}, got {text!r}",
                            "write segments TIME=CAMERA separated by ';', times in seconds with a unit")
    if not is_whole_number(ramp_steps) or ramp_steps < 1:
        raise ScheduleError("ramp_steps", f"a ramp moves in ramp_steps equal steps, got {ramp_steps!r}",
                            f"use an integer >= 1 (default {RAMP_STEPS}; 1 switches at the ramp's end)")
    pre = field_name if field_name.rsplit(".", 1)[-1] == "schedule" else f"{field_name}.schedule"
    raws = text.split(";")
    if len(raws) > MAX_SEGMENTS:
        raise ScheduleError(pre, f"{len(raws)} segments, more than {MAX_SEGMENTS}",
                            f"use at most {MAX_SEGMENTS} segments")
    segs: list[ScheduleSegment] = []
    prev = None
    if first is not None:
        segs.append(ScheduleSegment(0.0, first.to_text(), first))
        prev = first
    for i, raw in enumerate(raws):
        fld = f"{pre}[{i}]"
        seg = raw.strip()
        if not seg:
            raise ScheduleError(pre, f"empty segment {i} in {text!r}", "remove the extra ';'")
        ttext, body = _split_time(seg)
        ramp_end = None
        if ttext is None:
            if segs:
                raise ScheduleError(f"{fld}.start_s", f"segment {seg!r} has no start time",
                                    f"write TIME=CAMERA with TIME in seconds and a unit, e.g. {_EXAMPLE}")
            start = 0.0
        elif _ramp_parts(ttext) is not None:
            t0_text, t1_text = _ramp_parts(ttext)
            start = _time_s(f"{fld}.start_s", t0_text, seg)
            ramp_end = _time_s(f"{fld}.end_s", t1_text, seg)
            if not segs:
                raise ScheduleError(f"{fld}.start_s", f"the first segment {seg!r} is a ramp",
                                    "start with a camera at 0s and ramp from it later, e.g. clean;6s..8s=harsh")
            if not ramp_end > start:
                raise ScheduleError(f"{fld}.end_s", f"the ramp {seg!r} ends at {ramp_end:g} s, not after its "
                                    f"start {start:g} s", "write START..END with END later, e.g. 6s..8s=harsh")
        else:
            start = _time_s(f"{fld}.start_s", ttext, seg)
        if not body.strip():
            raise ScheduleError(fld, f"segment {seg!r} has no camera model", "write e.g. 8s=harsh or 8s=jpeg=30")
        if segs and not start > segs[-1].start_s:
            what = ("the [degrade] table is the camera from 0 s: the schedule's segments start after it"
                    if first is not None and len(segs) == 1 else
                    f"segment {seg!r} starts at {start:g} s, not after the previous segment's {segs[-1].start_s:g} s")
            raise ScheduleError(f"{fld}.start_s", what,
                                f"list the segments in time order with increasing start times, e.g. {_EXAMPLE}")
        if not segs and start != 0.0:
            raise ScheduleError(f"{fld}.start_s", f"the first segment {seg!r} starts at {start:g} s, not 0 s",
                                "start the first segment at 0s (or leave its time out), e.g. " + _EXAMPLE)
        model = parse_degrade(body.strip(), base=prev if prev is not None else base, field_name=fld)
        if ramp_end is None:
            segs.append(ScheduleSegment(start, body.strip(), model))
        else:  # the steps of the ramp from the previous camera to this one, the last at ramp_end
            n = int(ramp_steps)
            for k in range(1, n + 1):
                step = _canonical(blend_models(prev, model, k / n))
                m = parse_degrade(step, field_name=fld)  # the step is what its text says (round trips exactly)
                segs.append(ScheduleSegment(start + (ramp_end - start) * k / n, step, m, f"{body.strip()} {k}/{n}"))
        prev = model
    return CameraSchedule(tuple(segs))
