"""The camera of a camera-condition schedule (:mod:`sourceseek.world.camera_schedule`): one
:class:`~sourceseek.world.Camera` per segment; a frame taken at t renders with the segment active at t."""

from __future__ import annotations

from dataclasses import replace
from typing import Any, Sequence

import numpy as np

from .camera_model import CameraModel
from .camera_schedule import CameraSchedule
from .render import Camera
from .scenario import DegradeSpec

__all__ = ["ScheduledCamera", "camera_for_model"]


class ScheduledCamera:
    """One :class:`~sourceseek.world.Camera` per segment of a :class:`CameraSchedule` (cameras of
    equal models shared), all with the same scenario, background, scale and seed; a frame at time t
    is rendered by the camera of the segment active at t, so it is exactly the frame a camera with
    that segment's model alone renders for the same (position, frame index, velocity)."""

    def __init__(self, cameras: Sequence[Any], schedule: CameraSchedule):
        if len(cameras) != len(schedule):
            raise ValueError("one camera per schedule segment")
        self.cameras = tuple(cameras)
        self.schedule = schedule

    @classmethod
    def from_scenario(cls, scenario, schedule: CameraSchedule, *, scale: int = 2, seed: int | None = None,
                      background=None) -> "ScheduledCamera":
        """Cameras as :meth:`Camera.from_scenario` builds them, one per segment's model (segments with equal
        models share one; equal text is not enough, the text leaves out parameters and rounds levels)."""
        built: dict[CameraModel, Any] = {}
        cams = []
        for s in schedule.segments:
            if s.model not in built:
                built[s.model] = camera_for_model(scenario, s.model, scale=scale, seed=seed, background=background)
            cams.append(built[s.model])
        return cls(cams, schedule)

    def segment_at(self, t: float) -> int:
        return self.schedule.index_at(t)

    def at_time(self, t: float):
        """The camera that renders a frame taken at ``t`` (s)."""
        return self.cameras[self.schedule.index_at(t)]

    def render(self, p_px, frame_index: int = 0, *, t: float = 0.0, **kw) -> np.ndarray:
        """The frame taken at ``t`` (s): :meth:`Camera.render` of that segment's camera."""
        return self.at_time(t).render(p_px, frame_index, **kw)

    def label_delay_at(self, t: float) -> float:
        """Half the exposure (s) of the segment active at ``t``."""
        return self.at_time(t).label_delay_s

    @property
    def label_delay_s(self) -> float:
        """The largest label delay of any segment (s)."""
        return max(c.label_delay_s for c in self.cameras)

    def __getattr__(self, name):  # static layer, image shape, scenario...: the same for every segment
        if name in ("cameras", "schedule"):
            raise AttributeError(name)
        return getattr(self.cameras[0], name)

    def __repr__(self) -> str:
        return f"ScheduledCamera({self.schedule.to_text()!r}, {self.cameras[0]!r})"


def camera_for_model(scenario, model: CameraModel, *, scale: int = 2, seed: int | None = None, background=None):
    """The :class:`~sourceseek.world.Camera` of one segment: :meth:`Camera.from_scenario` of ``scenario`` with
    exactly ``model`` as its camera (the camera :class:`ScheduledCamera` holds for a segment with that model;
    for users that build a segment's camera only when a frame first needs it, e.g. the Gymnasium env)."""
    return Camera.from_scenario(replace(scenario, degrade=_fixed_spec(model)), scale=scale, seed=seed,
                                background=background)


def _fixed_spec(model: CameraModel):
    """A scenario ``[degrade]`` spec holding exactly ``model`` (no schedule)."""
    spec = DegradeSpec()
    object.__setattr__(spec, "_model", model)
    return spec
