"""Camera disturbances: noise, blur, brightness/contrast, and translucent occlusion bubbles.

All of it is seeded and a pure function of ``(spec, seed, frame_index)``: the same frame index
always gives the same disturbance, and consecutive frame indices give a continuous evolution
of the occlusion bubbles (they drift, pulse, vanish and reappear elsewhere).

Units: positions and radii in **map pixels**, intensities in 8-bit levels (0..255),
``blur_sigma_px`` in map pixels (scaled to render pixels by the camera), speeds in map
pixels per frame, lifetimes in frames.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np

from ..config import is_whole_number  # noqa: F401 (the world's modules import it from here)
from ..errors import ConfigError as ScenarioError  # the same class; importing scenario would close a circle
from ..errors import LimitError

__all__ = ["NoiseSpec", "NoiseRange", "OcclusionSpec", "Bubble", "bubbles_at", "BubbleTrack", "apply_noise", "noise_rng", "NO_NOISE"]


def _num(field: str, value, *, lo=None, hi=None, lo_open=False) -> float:
    if isinstance(value, bool):  # float(True) is 1.0: a level of 1 nobody wrote
        raise ScenarioError(field, f"expected a number, got {value!r}", "write a plain number")
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise ScenarioError(field, f"expected a number, got {value!r}", "write a plain number") from None
    if not math.isfinite(v):
        raise ScenarioError(field, f"must be finite, got {value!r}", "use a finite number")
    if lo is not None and (v < lo or (lo_open and v == lo)):
        rel = ">" if lo_open else ">="
        raise ScenarioError(field, f"must be {rel} {lo:g}, got {v:g}", f"use a value {rel} {lo:g}")
    if hi is not None and v > hi:
        raise ScenarioError(field, f"must be <= {hi:g}, got {v:g}", f"use a value <= {hi:g}")
    return v


@dataclass(frozen=True, kw_only=True)
class NoiseSpec:
    """Per-frame camera disturbances, applied after occlusions in this order:
    brightness/contrast, blur, Gaussian noise, salt-and-pepper.

    gaussian_std: std of additive Gaussian noise (8-bit levels, >= 0).
    salt_pepper: fraction of pixels (0..1) set to 0 or 255 (half each).
    blur_sigma_px: Gaussian blur std (map pixels, >= 0).
    brightness: additive offset (8-bit levels, -255..255).
    contrast: gain about mid-grey 127.5 (> 0; 1 = unchanged).
    The default is the identity (no disturbance)."""

    gaussian_std: float = 0.0
    salt_pepper: float = 0.0
    blur_sigma_px: float = 0.0
    brightness: float = 0.0
    contrast: float = 1.0

    def __post_init__(self):
        object.__setattr__(self, "gaussian_std", _num("noise.gaussian_std", self.gaussian_std, lo=0))
        object.__setattr__(self, "salt_pepper", _num("noise.salt_pepper", self.salt_pepper, lo=0, hi=1))
        object.__setattr__(self, "blur_sigma_px", _num("noise.blur_sigma_px", self.blur_sigma_px, lo=0))
        object.__setattr__(self, "brightness", _num("noise.brightness", self.brightness, lo=-255, hi=255))
        object.__setattr__(self, "contrast", _num("noise.contrast", self.contrast, lo=0, lo_open=True))

    @property
    def is_identity(self) -> bool:
        return (self.gaussian_std == 0 and self.salt_pepper == 0 and self.blur_sigma_px == 0
                and self.brightness == 0 and self.contrast == 1)

    @property
    def is_random(self) -> bool:
        return self.gaussian_std > 0 or self.salt_pepper > 0


NO_NOISE = NoiseSpec()


@dataclass(frozen=True, kw_only=True)
class OcclusionSpec:
    """Translucent occlusion "bubbles" (clouds, dust): discs of uniform intensity composited
    over the view as ``out = (1 - opacity) * img + opacity * intensity``.

    count: number of bubbles (>= 0). radius_px: mean radius (map px, > 0).
    radius_jitter: relative spread of the bubbles' radii, r_j = radius_px * (1 + jitter * U(-1, 1)), 0..0.9.
    opacity: 0..1. intensity: grey level 0..255 (uniform over the bubble).
    speed_px_per_frame: drift speed (map px per frame, >= 0; each bubble gets 0.5..1.5 x this).
    wobble: relative amplitude of the radius pulsation (0..0.9), period ``wobble_period_frames``.
    lifetime_frames: mean number of frames a bubble stays visible (> 0); it then vanishes for
    ``lifetime_frames * (1 - duty) / duty`` frames and reappears at a new random place.
    duty: fraction of the time a bubble is visible (0 < duty <= 1; 1 = always visible)."""

    count: int = 3
    radius_px: float = 8.0
    radius_jitter: float = 0.3
    opacity: float = 0.6
    intensity: float = 235.0
    speed_px_per_frame: float = 0.3
    wobble: float = 0.15
    wobble_period_frames: float = 60.0
    lifetime_frames: float = 150.0
    duty: float = 0.8

    def __post_init__(self):
        if not is_whole_number(self.count) or self.count < 0:
            raise ScenarioError("occlusion.count", f"must be a non-negative integer, got {self.count!r}",
                                "use 0, 1, 2, ...")
        from ..limits import MAX_OCCLUSION_BUBBLES

        if self.count > MAX_OCCLUSION_BUBBLES:
            raise LimitError("occlusion.count", f"{self.count:,} bubbles per frame, more than the limit of "
                             f"{MAX_OCCLUSION_BUBBLES:,} (sourceseek.limits.MAX_OCCLUSION_BUBBLES)",
                             "use a few bubbles (the paper uses 3)")
        object.__setattr__(self, "count", int(self.count))
        object.__setattr__(self, "radius_px", _num("occlusion.radius_px", self.radius_px, lo=0, lo_open=True))
        object.__setattr__(self, "radius_jitter", _num("occlusion.radius_jitter", self.radius_jitter, lo=0, hi=0.9))
        object.__setattr__(self, "opacity", _num("occlusion.opacity", self.opacity, lo=0, hi=1))
        object.__setattr__(self, "intensity", _num("occlusion.intensity", self.intensity, lo=0, hi=255))
        object.__setattr__(self, "speed_px_per_frame",
                           _num("occlusion.speed_px_per_frame", self.speed_px_per_frame, lo=0))
        object.__setattr__(self, "wobble", _num("occlusion.wobble", self.wobble, lo=0, hi=0.9))
        object.__setattr__(self, "wobble_period_frames",
                           _num("occlusion.wobble_period_frames", self.wobble_period_frames, lo=0, lo_open=True))
        object.__setattr__(self, "lifetime_frames",
                           _num("occlusion.lifetime_frames", self.lifetime_frames, lo=0, lo_open=True))
        object.__setattr__(self, "duty", _num("occlusion.duty", self.duty, lo=0, lo_open=True, hi=1))

    @property
    def is_active(self) -> bool:
        return self.count > 0 and self.opacity > 0


@dataclass(frozen=True)
class Bubble:
    """One visible occlusion bubble at one frame: centre (x, y) and radius in map px."""

    x: float
    y: float
    radius: float
    opacity: float
    intensity: float


_OCC_STREAM = 0x0CC1  # seed-sequence tags keep the random streams independent
_NOISE_STREAM = 0x9015E


@functools.lru_cache(maxsize=4096)
def _bubble_params(seed: int, j: int) -> tuple[float, ...]:
    return tuple(np.random.default_rng([seed, _OCC_STREAM, j]).random(8).tolist())


@functools.lru_cache(maxsize=4096)
def _appearance_place(seed: int, j: int, cycle: int) -> tuple[float, float]:
    return tuple(np.random.default_rng([seed, _OCC_STREAM, j, cycle]).random(2).tolist())


def bubbles_at(spec: OcclusionSpec | None, seed: int, frame_index: int, width_px: float,
               height_px: float) -> list[Bubble]:
    """The bubbles visible at ``frame_index`` (pure function of its arguments)."""
    if spec is None or not spec.is_active:
        return []
    f = float(frame_index)
    out = []
    for j in range(spec.count):
        u = _bubble_params(int(seed) & 0xFFFFFFFF, j)
        r0 = spec.radius_px * (1.0 + spec.radius_jitter * (2.0 * u[0] - 1.0))
        visible_len = spec.lifetime_frames * (0.5 + u[1])
        period = visible_len / spec.duty
        t = f + u[2] * period
        cycle = math.floor(t / period)
        t_in = t - cycle * period
        if spec.duty < 1.0 and t_in >= visible_len:
            continue
        if spec.duty < 1.0:
            # each appearance starts at a fresh place
            rc = _appearance_place(int(seed) & 0xFFFFFFFF, j, cycle & 0xFFFFFFFF)
            x0, y0 = rc[0] * width_px, rc[1] * height_px
            age = t_in
        else:
            x0, y0 = u[3] * width_px, u[4] * height_px
            age = f
        ang = 2.0 * math.pi * u[5]
        speed = spec.speed_px_per_frame * (0.5 + u[6])
        radius = r0 * (1.0 + spec.wobble * math.sin(2.0 * math.pi * f / spec.wobble_period_frames
                                                   + 2.0 * math.pi * u[7]))
        # drift, wrapping around the map with a margin of one radius so bubbles leave and re-enter
        span_x, span_y = width_px + 2.0 * r0, height_px + 2.0 * r0
        x = (x0 + r0 + speed * math.cos(ang) * age) % span_x - r0
        y = (y0 + r0 + speed * math.sin(ang) * age) % span_y - r0
        out.append(Bubble(x, y, radius, spec.opacity, spec.intensity))
    return out


class BubbleTrack:
    """:func:`bubbles_at` for one (spec, seed, map size), the per-bubble constants computed once:
    ``track(frame_index)`` gives each visible bubble's (x, y, radius) as :func:`bubbles_at` computes
    them, float for float (the same operations in the same order; tested), without the Bubble objects
    (the camera model's renderer calls it every frame)."""

    def __init__(self, spec: OcclusionSpec, seed: int, width_px: float, height_px: float):
        self.spec = spec
        self.seed = int(seed) & 0xFFFFFFFF
        self.width, self.height = width_px, height_px
        self.blinks = spec.duty < 1.0
        self.tracks = []
        for j in range(spec.count if spec.is_active else 0):
            u = _bubble_params(self.seed, j)
            r0 = spec.radius_px * (1.0 + spec.radius_jitter * (2.0 * u[0] - 1.0))
            visible_len = spec.lifetime_frames * (0.5 + u[1])
            period = visible_len / spec.duty
            ang = 2.0 * math.pi * u[5]
            speed = spec.speed_px_per_frame * (0.5 + u[6])
            self.tracks.append((j, r0, visible_len, period, u[2] * period, u[3] * width_px + r0,
                                u[4] * height_px + r0, speed * math.cos(ang), speed * math.sin(ang),
                                2.0 * math.pi * u[7], width_px + 2.0 * r0, height_px + 2.0 * r0))
        self._places: dict = {}

    def __call__(self, frame_index: int) -> list:
        spec = self.spec
        f = float(frame_index)
        wob = 2.0 * math.pi * f / spec.wobble_period_frames
        wobble = spec.wobble
        out = []
        for j, r0, visible_len, period, phase, x0r, y0r, vx, vy, ph7, span_x, span_y in self.tracks:
            age = f
            if self.blinks:
                t = f + phase
                cycle = math.floor(t / period)
                t_in = t - cycle * period
                if t_in >= visible_len:
                    continue
                key = (j, cycle)
                xy = self._places.get(key)
                if xy is None:
                    if len(self._places) > 4096:
                        self._places.clear()
                    rc = _appearance_place(self.seed, j, cycle & 0xFFFFFFFF)
                    xy = self._places[key] = (rc[0] * self.width + r0, rc[1] * self.height + r0)
                x0r, y0r = xy
                age = t_in
            radius = r0 * (1.0 + wobble * math.sin(wob + ph7))
            out.append(((x0r + vx * age) % span_x - r0, (y0r + vy * age) % span_y - r0, radius))
        return out


def noise_rng(seed: int, frame_index: int) -> np.random.Generator:
    return np.random.default_rng([int(seed) & 0xFFFFFFFF, _NOISE_STREAM, int(frame_index) & 0xFFFFFFFFFFFF])


def apply_noise(img: np.ndarray, spec: NoiseSpec, rng: np.random.Generator, scale: int) -> np.ndarray:
    """Apply ``spec`` to a float32 (H, W, 3) image in 0..255 (returns float32, unclipped).
    Order: brightness/contrast, blur (sigma in map px x ``scale``), Gaussian noise, salt-and-pepper."""
    f = img
    if spec.contrast != 1.0 or spec.brightness != 0.0:
        f = (f - np.float32(127.5)) * np.float32(spec.contrast) + np.float32(127.5 + spec.brightness)
    if spec.blur_sigma_px > 0:
        from scipy.ndimage import gaussian_filter

        sig = spec.blur_sigma_px * scale
        f = gaussian_filter(f, sigma=(sig, sig, 0), mode="nearest")
    if spec.gaussian_std > 0:
        f = f + rng.standard_normal(f.shape, dtype=np.float32) * np.float32(spec.gaussian_std)
    if spec.salt_pepper > 0:
        f = np.array(f, dtype=np.float32, copy=True)
        u = rng.random(f.shape[:2])
        f[u < spec.salt_pepper / 2] = 0.0
        f[(u >= spec.salt_pepper / 2) & (u < spec.salt_pepper)] = 255.0
    return f


def _range(field: str, value, lo=None, hi=None) -> tuple[float, float]:
    try:
        a, b = value
    except (TypeError, ValueError):
        raise ScenarioError(field, f"expected a range (low, high), got {value!r}", "write it as (low, high)") from None
    a = _num(field, a, lo=lo, hi=hi)
    b = _num(field, b, lo=lo, hi=hi)
    if b < a:
        raise ScenarioError(field, f"range ({a:g}, {b:g}) has high < low", "swap the two values")
    return (a, b)


@dataclass(frozen=True, kw_only=True)
class NoiseRange:
    """Per-image random :class:`NoiseSpec` for training variety: each field is a uniform range
    (low, high) in the units of :class:`NoiseSpec`. ``sample(rng)`` draws one NoiseSpec.
    The default is mild camera noise (what the exporter uses unless told otherwise)."""

    gaussian_std: tuple[float, float] = (0.0, 6.0)
    salt_pepper: tuple[float, float] = (0.0, 0.0)
    blur_sigma_px: tuple[float, float] = (0.0, 0.3)
    brightness: tuple[float, float] = (-15.0, 15.0)
    contrast: tuple[float, float] = (0.85, 1.15)

    def __post_init__(self):
        object.__setattr__(self, "gaussian_std", _range("noise.gaussian_std", self.gaussian_std, lo=0))
        object.__setattr__(self, "salt_pepper", _range("noise.salt_pepper", self.salt_pepper, lo=0, hi=1))
        object.__setattr__(self, "blur_sigma_px", _range("noise.blur_sigma_px", self.blur_sigma_px, lo=0))
        object.__setattr__(self, "brightness", _range("noise.brightness", self.brightness, lo=-255, hi=255))
        c = _range("noise.contrast", self.contrast, lo=0)
        if c[0] <= 0:
            raise ScenarioError("noise.contrast", f"contrast must be > 0, got {c[0]:g}", "use a range inside (0, inf)")
        object.__setattr__(self, "contrast", c)

    def sample(self, rng: np.random.Generator) -> NoiseSpec:
        u = rng.random(5)
        lerp = lambda r, t: r[0] + (r[1] - r[0]) * t  # noqa: E731
        return NoiseSpec(gaussian_std=lerp(self.gaussian_std, u[0]), salt_pepper=lerp(self.salt_pepper, u[1]),
                         blur_sigma_px=lerp(self.blur_sigma_px, u[2]), brightness=lerp(self.brightness, u[3]),
                         contrast=lerp(self.contrast, u[4]))
