"""The camera model: a physically parametrised, seeded degradation of every frame.

A :class:`CameraModel` is a tree of frozen, validated dataclasses, one per physical effect.
Every effect is a pure function of ``(model, seed, frame_index)`` (and, for motion blur, the
robot's velocity), so a frame can be re-rendered bit for bit. The pipeline (what happens in
what order, see :mod:`.camera_pipeline`) follows the light:

1. **scene**: the map (background, obstacle, source) and the robot, time-averaged over the
   exposure (``motion_blur``; only the robot moves, the camera is fixed overhead); the
   spatially varying regions (``shadow`` band, ``haze_band``, a second ``texture`` meeting the
   first along a seam) and the uniform ``contrast``, ``haze`` and ``glare``;
2. **optics**: ``defocus``, a disc (pillbox) point-spread function;
3. the translucent occlusion bubbles (``occlusion``), composited after the optics;
4. **light level** (``low_light``) and **sensor** (``noise``: shot + read noise at a given
   signal-to-noise ratio), 8-bit quantisation;
5. **JPEG** compression (Pillow, 4:4:4 chroma).

Text form (CLI ``--degrade`` and the scenario's ``[degrade]`` table): comma-separated items,
each a preset name (``clean``, ``mild``, ``harsh``) or ``NAME=LEVEL``; later items override
earlier ones, e.g. ``harsh,jpeg=50`` or ``motion_blur=5ms,jpeg=30``. See :data:`ITEMS` for the
names, their levels and units, and :data:`PRESETS`.

Units: lengths in **map pixels** (scaled to render pixels by the camera), times in seconds
(``motion_blur`` levels take a unit: ``5ms``, ``0.005s``, ``5000us``), velocities in map px/s,
intensities as fractions of full scale.
"""

from __future__ import annotations

import difflib
import math
import re
from dataclasses import dataclass, field, fields, replace
from pathlib import Path
from typing import Any, Mapping

from .disturbances import OcclusionSpec, is_whole_number
from ..errors import ConfigError as ScenarioError  # the same class; importing scenario would close a circle

__all__ = [
    "MotionBlur", "Defocus", "SensorNoise", "Lighting", "Haze", "Glare", "Jpeg", "Regions", "CameraModel",
    "PRESETS", "ITEMS", "parse_degrade", "degrade_from_table",
]


def _num(fld: str, value, *, lo=None, hi=None, lo_open=False, hi_open=False, fix: str | None = None) -> float:
    if isinstance(value, bool):
        raise ScenarioError(fld, f"expected a number, got {value!r}", fix or "write a plain number")
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise ScenarioError(fld, f"expected a number, got {value!r}", fix or "write a plain number") from None
    if not math.isfinite(v):
        raise ScenarioError(fld, f"must be finite, got {value!r}", fix or "use a finite number")
    lo_bad = lo is not None and (v < lo or (lo_open and v == lo))
    hi_bad = hi is not None and (v > hi or (hi_open and v == hi))
    if lo_bad or hi_bad:
        rng = (f"{'(' if lo_open else '['}{'-inf' if lo is None else f'{lo:g}'}, "
               f"{'inf' if hi is None else f'{hi:g}'}{')' if hi_open or hi is None else ']'}")
        raise ScenarioError(fld, f"must be in {rng}, got {v:g}", fix or f"use a value in {rng}")
    return v


# --------------------------------------------------------------------------- the effects


@dataclass(frozen=True, kw_only=True)
class MotionBlur:
    """The robot's own motion during the exposure.

    exposure_s: shutter open time (s, 0..0.1). The robot is drawn time-averaged along its path
      over the exposure, centred on the position handed to ``Camera.render``: that position, the
      label, is the **mid-exposure** position (the loop sees it ``exposure_s / 2`` late,
      ``Camera.label_delay_s``). At the dither's a*omega = 400 px/s a 5 ms exposure is a 2 px streak.
    speed_px_s: speed used when ``render`` is given no velocity (dataset and evaluation frames, map
      px/s; direction drawn from (seed, frame)); None = the scenario's dither speed a*omega."""

    exposure_s: float = 0.0
    speed_px_s: float | None = None

    def __post_init__(self):
        object.__setattr__(self, "exposure_s", _num("motion_blur.exposure_s", self.exposure_s, lo=0, hi=0.1,
                                                    fix="give the exposure in seconds, e.g. 0.005 (5 ms)"))
        if self.speed_px_s is not None:
            object.__setattr__(self, "speed_px_s", _num("motion_blur.speed_px_s", self.speed_px_s, lo=0,
                                                        fix="give a speed in map px/s, e.g. 400"))

    @property
    def active(self) -> bool:
        return self.exposure_s > 0


@dataclass(frozen=True, kw_only=True)
class Defocus:
    """Out-of-focus optics: a disc point-spread function of radius ``radius_px`` (circle of
    confusion, map px, 0..10; anti-aliased edge)."""

    radius_px: float = 0.0

    def __post_init__(self):
        object.__setattr__(self, "radius_px", _num("defocus.radius_px", self.radius_px, lo=0, hi=10,
                                                   fix="give the blur-disc radius in map px, e.g. 0.5"))

    @property
    def active(self) -> bool:
        return self.radius_px > 0


@dataclass(frozen=True, kw_only=True)
class SensorNoise:
    """Shot + read noise. The variance in 8-bit levels at signal I (after the light level) is
    ``var(I) = A * I + B``, with A, B set so that at the reference level ``reference_level``
    (8-bit, full light) the signal-to-noise ratio is ``snr`` and a share ``read_fraction`` of the
    variance is read noise (signal independent): B = read_fraction * (ref/snr)^2,
    A = (1 - read_fraction) * (ref/snr)^2 / ref. Darker pixels (``low_light``, shadows) therefore
    get a lower SNR, as on a real sensor. Independent per pixel and channel.
    snr: > 0 (linear; 0 = off). read_fraction: 0..1. reference_level: 1..255."""

    snr: float = 0.0
    read_fraction: float = 0.25
    reference_level: float = 127.5

    def __post_init__(self):
        object.__setattr__(self, "snr", _num("noise.snr", self.snr, lo=0, hi=1e6,
                                             fix="give the signal-to-noise ratio at mid-grey, e.g. 20 (or 26dB)"))
        object.__setattr__(self, "read_fraction", _num("noise.read_fraction", self.read_fraction, lo=0, hi=1))
        object.__setattr__(self, "reference_level", _num("noise.reference_level", self.reference_level, lo=1,
                                                         hi=255))

    @property
    def active(self) -> bool:
        return self.snr > 0

    def variance_coefficients(self) -> tuple[float, float]:
        """(A, B) of var(I) = A * I + B, 8-bit levels."""
        s2 = (self.reference_level / self.snr) ** 2
        return (1.0 - self.read_fraction) * s2 / self.reference_level, self.read_fraction * s2


@dataclass(frozen=True, kw_only=True)
class Lighting:
    """Scene illumination. light: light level relative to nominal (0 < light <= 1; the exposure
    is not compensated, so the frame gets darker and, with ``noise``, noisier). contrast: scene
    contrast about the frame's mean grey (0 < contrast <= 1; flat, overcast light)."""

    light: float = 1.0
    contrast: float = 1.0

    def __post_init__(self):
        object.__setattr__(self, "light", _num("low_light.light", self.light, lo=0, hi=1, lo_open=True,
                                               fix="give the light level as a fraction in (0, 1], e.g. 0.5"))
        object.__setattr__(self, "contrast", _num("contrast.contrast", self.contrast, lo=0, hi=1, lo_open=True,
                                                  fix="give the contrast as a fraction in (0, 1], e.g. 0.7"))

    @property
    def active(self) -> bool:
        return self.light != 1.0 or self.contrast != 1.0


HAZE_AIRLIGHT_RGB = (200.0, 206.0, 214.0)


@dataclass(frozen=True, kw_only=True)
class Haze:
    """Uniform atmospheric haze (Koschmieder): ``I' = t * I + (1 - t) * airlight`` with
    transmission t = 1 - density. density: 0..0.95. airlight: RGB 0..255."""

    density: float = 0.0
    airlight: tuple[float, float, float] = HAZE_AIRLIGHT_RGB

    def __post_init__(self):
        object.__setattr__(self, "density", _num("haze.density", self.density, lo=0, hi=0.95,
                                                 fix="give the airlight share 1 - transmission in [0, 0.95]"))
        try:
            a = tuple(_num(f"haze.airlight[{i}]", v, lo=0, hi=255) for i, v in enumerate(self.airlight))
        except TypeError:
            raise ScenarioError("haze.airlight", f"expected RGB (r, g, b), got {self.airlight!r}",
                                "write three levels 0..255") from None
        if len(a) != 3:
            raise ScenarioError("haze.airlight", f"expected 3 values, got {len(a)}", "write three levels 0..255")
        object.__setattr__(self, "airlight", a)

    @property
    def active(self) -> bool:
        return self.density > 0


@dataclass(frozen=True, kw_only=True)
class Glare:
    """Veiling glare (sun glint, lens flare): white light added as a Gaussian spot of peak
    ``strength`` x 255 levels and std ``width_frac`` x the map diagonal, at a place drawn from the
    seed (fixed over the run, like the sun). strength: 0..1. width_frac: 0.01..1."""

    strength: float = 0.0
    width_frac: float = 0.25

    def __post_init__(self):
        object.__setattr__(self, "strength", _num("glare.strength", self.strength, lo=0, hi=1,
                                                  fix="give the peak added light as a fraction of 255 in [0, 1]"))
        object.__setattr__(self, "width_frac", _num("glare.width_frac", self.width_frac, lo=0.01, hi=1))

    @property
    def active(self) -> bool:
        return self.strength > 0


@dataclass(frozen=True, kw_only=True)
class Jpeg:
    """JPEG compression of the 8-bit frame with Pillow at ``quality`` (1..100, 4:4:4 chroma, so
    8 x 8 blocks are independent); None = off."""

    quality: int | None = None

    def __post_init__(self):
        if self.quality is not None:
            q = _num("jpeg.quality", self.quality, lo=1, hi=100, fix="give a JPEG quality 1..100, e.g. 30")
            if q != int(q):
                raise ScenarioError("jpeg.quality", f"must be an integer, got {self.quality!r}",
                                    "give a JPEG quality 1..100, e.g. 30")
            object.__setattr__(self, "quality", int(q))

    @property
    def active(self) -> bool:
        return self.quality is not None


@dataclass(frozen=True, kw_only=True)
class Regions:
    """Complexity that varies across the map, so that a path crosses easy and hard regions.
    All three are vertical bands with irregular (seeded), soft (``edge_px``) edges, at fixed
    fractions of the map width (x right): the paper's start (25, 5) -> source (90, 30) crosses them.

    shadow: light lost in a cloud shadow covering x from 30 % to 55 % of the width (0..0.95).
    haze_band: haze density (as :class:`Haze`) in a band from 62 % to 88 % of the width (0..0.95).
    texture: a second background (shipped name or image file) right of a seam at 45 % of the width.
    edge_px: width of the soft edges (map px, > 0)."""

    shadow: float = 0.0
    haze_band: float = 0.0
    texture: str | None = None
    edge_px: float = 2.0

    SHADOW_SPAN = (0.30, 0.55)
    HAZE_SPAN = (0.62, 0.88)
    TEXTURE_SEAM = 0.45

    def __post_init__(self):
        object.__setattr__(self, "shadow", _num("shadow.depth", self.shadow, lo=0, hi=0.95,
                                                fix="give the light lost in the shadow as a fraction in [0, 0.95]"))
        object.__setattr__(self, "haze_band", _num("haze_band.density", self.haze_band, lo=0, hi=0.95,
                                                   fix="give the band's haze density in [0, 0.95]"))
        object.__setattr__(self, "edge_px", _num("regions.edge_px", self.edge_px, lo=0, lo_open=True))
        if self.texture is not None:
            if not isinstance(self.texture, str) or not self.texture.strip():
                raise ScenarioError("texture", f"expected a background name or image file, got {self.texture!r}",
                                    "write a shipped name (see `sourceseek backgrounds`) or an image path")
            from .background import background_path

            try:
                background_path(self.texture)
            except ScenarioError as exc:
                raise ScenarioError("texture", exc.problem, exc.fix) from None

    @property
    def active(self) -> bool:
        return self.shadow > 0 or self.haze_band > 0 or self.texture is not None


@dataclass(frozen=True, kw_only=True)
class CameraModel:
    """Every effect of the camera model (see the module doc); the default is the identity
    (``clean``: byte-identical to a camera without a model). ``occlusion`` is the world's
    :class:`OcclusionSpec` (or None). ``pool_size``: per camera, the sensor noise (and JPEG) of
    the static scene is precomputed in this many realisations and each 8-row band of a frame
    (a row of 8 x 8 blocks) takes one of them, chosen from (seed, frame); the blocks the robot or
    a bubble touches get fresh noise. Build with :func:`parse_degrade` or :data:`PRESETS`."""

    motion_blur: MotionBlur = field(default_factory=MotionBlur)
    defocus: Defocus = field(default_factory=Defocus)
    noise: SensorNoise = field(default_factory=SensorNoise)
    lighting: Lighting = field(default_factory=Lighting)
    haze: Haze = field(default_factory=Haze)
    glare: Glare = field(default_factory=Glare)
    jpeg: Jpeg = field(default_factory=Jpeg)
    occlusion: OcclusionSpec | None = None
    regions: Regions = field(default_factory=Regions)
    pool_size: int = 64

    def __post_init__(self):
        for f in fields(self):
            if f.name in ("occlusion", "pool_size"):
                continue
            want = {"motion_blur": MotionBlur, "defocus": Defocus, "noise": SensorNoise, "lighting": Lighting,
                    "haze": Haze, "glare": Glare, "jpeg": Jpeg, "regions": Regions}[f.name]
            if not isinstance(getattr(self, f.name), want):
                raise ScenarioError(f"camera_model.{f.name}", f"expected a {want.__name__}, got "
                                    f"{getattr(self, f.name)!r}", f"pass {want.__name__}(...)")
        if self.occlusion is not None and not isinstance(self.occlusion, OcclusionSpec):
            raise ScenarioError("camera_model.occlusion", f"expected an OcclusionSpec or None, got {self.occlusion!r}",
                                "pass OcclusionSpec(count=...)")
        if not is_whole_number(self.pool_size) or not 1 <= self.pool_size <= 4096:
            raise ScenarioError("camera_model.pool_size", f"must be an integer in 1..4096, got {self.pool_size!r}",
                                "use e.g. 64")
        object.__setattr__(self, "pool_size", int(self.pool_size))

    @property
    def occlusion_active(self) -> bool:
        return self.occlusion is not None and self.occlusion.is_active

    @property
    def has_image_effects(self) -> bool:
        """An effect other than the occlusion bubbles (motion blur, defocus, sensor noise, lighting, haze, glare,
        JPEG, regions): what makes a camera degraded rather than clean or occluded."""
        return (self.motion_blur.active or self.defocus.active or self.noise.active or self.lighting.active
                or self.haze.active or self.glare.active or self.jpeg.active or self.regions.active)

    @property
    def is_identity(self) -> bool:
        return not (self.has_image_effects or self.occlusion_active)

    @property
    def label_delay_s(self) -> float:
        """Half the exposure (s): the label is the mid-exposure position."""
        return 0.5 * self.motion_blur.exposure_s

    def to_text(self) -> str:
        """Canonical ``NAME=LEVEL`` items (``clean`` for the identity); parses back to an equal model
        up to the parameters the text form does not carry (those keep their defaults)."""
        items = [f"{name}={it.format(self)}" for name, it in ITEMS.items() if it.is_set(self)]
        return ",".join(items) if items else "clean"

    def __str__(self) -> str:
        return self.to_text()


# --------------------------------------------------------------------------- text form


def _strip_unit(fld: str, level, units: tuple[str, ...]) -> str:
    s = str(level).strip().lower()
    for u in units:
        if s.endswith(u):
            return s[: -len(u)].strip()
    return s


def _duration_s(fld: str, level) -> float:
    if isinstance(level, (int, float)) and not isinstance(level, bool):
        raise ScenarioError(fld, f"exposure {level!r} has no unit", f'write it with a unit, e.g. "{level:g}ms"')
    s = str(level).strip().lower().replace("µs", "us")
    m = re.fullmatch(r"([0-9]*\.?[0-9]+(?:e[-+]?[0-9]+)?)\s*(ms|us|s)", s)
    if not m:
        if re.fullmatch(r"[0-9]*\.?[0-9]+(?:e[-+]?[0-9]+)?", s):
            raise ScenarioError(fld, f"exposure {level!r} has no unit", f"write it with a unit, e.g. {s}ms")
        raise ScenarioError(fld, f"cannot read the exposure time {level!r}", "write e.g. 5ms, 0.005s or 5000us")
    v = float(m.group(1)) * {"s": 1.0, "ms": 1e-3, "us": 1e-6}[m.group(2)]
    if v > 0.1:
        raise ScenarioError(fld, f"exposure {level!r} exceeds 100 ms", "use an exposure of at most 100ms")
    return v


def _level_num(fld: str, level, **kw) -> float:
    if isinstance(level, str):
        level = level.strip()
    return _num(fld, level, **kw)


def _snr(fld: str, level) -> float:
    if isinstance(level, str) and level.strip().lower().endswith("db"):
        db = _num(fld, level.strip()[:-2], lo=-20, hi=120, fix="write e.g. noise=26dB or noise=20 (linear SNR)")
        return 10.0 ** (db / 20.0)
    return _level_num(fld, level, lo=0, lo_open=True, hi=1e6, fix="give the SNR at mid-grey, e.g. noise=20 or 26dB")


def _fmt(v: float) -> str:
    return f"{v:.6g}"


@dataclass(frozen=True)
class _Item:
    help: str
    apply: Any  # (model, field_name, level) -> model
    format: Any  # model -> str
    is_set: Any  # model -> bool


def _set_sub(model: CameraModel, attr: str, **kw) -> CameraModel:
    return replace(model, **{attr: replace(getattr(model, attr), **kw)})


def _occlusion(m: CameraModel, fld: str, level) -> CameraModel:
    if isinstance(level, str) and level.strip().lower() in ("on", "true"):
        return replace(m, occlusion=OcclusionSpec())
    if isinstance(level, str) and level.strip().lower() in ("off", "false", "none"):
        return replace(m, occlusion=None)
    n = _level_num(fld, level, lo=0, hi=100, fix="give the number of bubbles, e.g. occlusion=3 (or on/off)")
    if n != int(n):
        raise ScenarioError(fld, f"the number of bubbles must be an integer, got {level!r}", "write e.g. occlusion=3")
    return replace(m, occlusion=OcclusionSpec(count=int(n)) if n > 0 else None)


def _jpeg(m: CameraModel, fld: str, level) -> CameraModel:
    if isinstance(level, str) and level.strip().lower() in ("off", "none"):
        return _set_sub(m, "jpeg", quality=None)
    q = _level_num(fld, level, lo=1, hi=100, fix="give a JPEG quality 1..100, e.g. jpeg=30 (or off)")
    if q != int(q):
        raise ScenarioError(fld, f"the quality must be an integer, got {level!r}", "write e.g. jpeg=30")
    return _set_sub(m, "jpeg", quality=int(q))


def _texture(m: CameraModel, fld: str, level) -> CameraModel:
    if not isinstance(level, str):
        raise ScenarioError(fld, f"expected a background name or image file, got {level!r}",
                            "write e.g. texture=cracked_land")
    s = level.strip()
    if s.lower() in ("off", "none"):
        return _set_sub(m, "regions", texture=None)
    try:
        return _set_sub(m, "regions", texture=s)
    except ScenarioError as exc:
        raise ScenarioError(fld, exc.problem, exc.fix) from None


def _frac(attr: str, sub: str, lo_open: bool, hi: float, example: str):
    def apply(m, fld, level):
        v = _level_num(fld, level, lo=0, lo_open=lo_open, hi=hi, fix=f"give a fraction, e.g. {example}")
        return _set_sub(m, attr, **{sub: v})
    return apply


ITEMS: dict[str, _Item] = {
    "motion_blur": _Item(
        "exposure time with a unit (5ms, 0.005s): the robot streaks over its own motion; label at mid-exposure",
        lambda m, f, lv: _set_sub(m, "motion_blur", exposure_s=_duration_s(f, lv)),
        lambda m: f"{_fmt(m.motion_blur.exposure_s * 1e3)}ms", lambda m: m.motion_blur.active),
    "defocus": _Item(
        "blur-disc radius, map px (0.5 = mild, 1.5 = strong)",
        lambda m, f, lv: _set_sub(m, "defocus", radius_px=_level_num(
            f, _strip_unit(f, lv, ("px",)), lo=0, hi=10, fix="give the blur-disc radius in map px, e.g. defocus=1")),
        lambda m: _fmt(m.defocus.radius_px), lambda m: m.defocus.active),
    "noise": _Item(
        "sensor SNR at mid-grey, linear (20) or in dB (26dB); shot + read noise",
        lambda m, f, lv: _set_sub(m, "noise", snr=_snr(f, lv)),
        lambda m: _fmt(m.noise.snr), lambda m: m.noise.active),
    "low_light": _Item(
        "light level, fraction of nominal in (0, 1]",
        _frac("lighting", "light", True, 1.0, "low_light=0.5"),
        lambda m: _fmt(m.lighting.light), lambda m: m.lighting.light != 1.0),
    "contrast": _Item(
        "scene contrast, fraction in (0, 1]",
        _frac("lighting", "contrast", True, 1.0, "contrast=0.7"),
        lambda m: _fmt(m.lighting.contrast), lambda m: m.lighting.contrast != 1.0),
    "haze": _Item(
        "uniform haze density 1 - transmission, [0, 0.95]",
        _frac("haze", "density", False, 0.95, "haze=0.3"),
        lambda m: _fmt(m.haze.density), lambda m: m.haze.active),
    "glare": _Item(
        "veiling glare peak, fraction of full scale [0, 1]",
        _frac("glare", "strength", False, 1.0, "glare=0.4"),
        lambda m: _fmt(m.glare.strength), lambda m: m.glare.active),
    "jpeg": _Item("JPEG quality 1..100 (or off)", _jpeg, lambda m: str(m.jpeg.quality), lambda m: m.jpeg.active),
    "occlusion": _Item(
        "number of translucent occlusion bubbles (or on/off)", _occlusion,
        lambda m: str(m.occlusion.count) if m.occlusion is not None else "off",
        lambda m: m.occlusion is not None),
    "shadow": _Item(
        "light lost in the cloud-shadow band (x 30-55 % of the width), [0, 0.95]",
        _frac("regions", "shadow", False, 0.95, "shadow=0.5"),
        lambda m: _fmt(m.regions.shadow), lambda m: m.regions.shadow > 0),
    "haze_band": _Item(
        "haze density in the haze band (x 62-88 % of the width), [0, 0.95]",
        _frac("regions", "haze_band", False, 0.95, "haze_band=0.6"),
        lambda m: _fmt(m.regions.haze_band), lambda m: m.regions.haze_band > 0),
    "texture": _Item(
        "second background right of a seam at 45 % of the width (name or file, or off)", _texture,
        lambda m: str(m.regions.texture), lambda m: m.regions.texture is not None),
}

PRESET_TEXT: dict[str, str] = {
    "clean": "",
    "mild": "motion_blur=5ms,defocus=0.4,noise=40,low_light=0.85,contrast=0.9,haze=0.1,glare=0.15,jpeg=75,"
            "shadow=0.3,haze_band=0.25",
    "harsh": "motion_blur=8ms,defocus=0.8,noise=15,low_light=0.6,contrast=0.8,haze=0.2,glare=0.3,jpeg=40,"
             "shadow=0.5,haze_band=0.5",
}
"""The presets as item text. None of them has occlusion bubbles (a separate regime; add
``occlusion=3``) or a second texture (add ``texture=NAME``)."""


def _suggest(name: str) -> str:
    close = difflib.get_close_matches(name, list(ITEMS) + list(PRESET_TEXT), n=1)
    hint = f"did you mean {close[0]!r}? " if close else ""
    return (f"{hint}use a preset ({', '.join(PRESET_TEXT)}) or NAME=LEVEL with NAME one of "
            f"{', '.join(ITEMS)}")


def parse_degrade(text: str | None, *, base: CameraModel | None = None, field_name: str = "degrade") -> CameraModel:
    """Parse ``"harsh,jpeg=50"``-style text into a :class:`CameraModel` (items applied left to
    right onto ``base``, default the identity). Errors name the field ``degrade.NAME`` (``degrade``
    for a bad preset or item syntax; ``field_name`` replaces ``degrade``)."""
    model = base if base is not None else CameraModel()
    if text is None:
        return model
    if not isinstance(text, str):
        raise ScenarioError(field_name, f"expected text such as 'harsh' or 'motion_blur=5ms,jpeg=30', got {text!r}",
                            "pass a preset name or NAME=LEVEL items separated by commas")
    if not text.strip():
        return model
    if ";" in text or re.match(r"\s*[-+]?[0-9.]", text):
        raise ScenarioError(field_name, f"{text!r} is a camera-condition schedule (segments TIME=CAMERA separated by "
                            "';'), and this use takes one camera model",
                            "give one camera model here (e.g. harsh or motion_blur=5ms,jpeg=30); schedules run in "
                            "the closed loop (sourceseek run --degrade, reproduce --degrade)")
    for raw in text.split(","):
        item = raw.strip()
        if not item:
            raise ScenarioError(field_name, f"empty item in {text!r}", "remove the extra comma")
        if "=" not in item:
            name = item.lower()
            if name not in PRESET_TEXT:
                raise ScenarioError(field_name, f"unknown preset {item!r}", _suggest(name))
            model = _apply_items(CameraModel(pool_size=model.pool_size), PRESET_TEXT[name], field_name)
            continue
        name, level = (s.strip() for s in item.split("=", 1))
        model = apply_item(model, name, level, field_name=field_name)
    return model


def _apply_items(model: CameraModel, text: str, field_name: str) -> CameraModel:
    for item in filter(None, text.split(",")):
        name, level = item.split("=", 1)
        model = apply_item(model, name, level, field_name=field_name)
    return model


def _fld(field_name: str, key: str) -> str:
    return f"{field_name} {key}" if field_name.startswith("-") else f"{field_name}.{key}"


def apply_item(model: CameraModel, name: str, level, *, field_name: str = "degrade") -> CameraModel:
    """``model`` with one ``NAME=LEVEL`` item applied (level: text or a number)."""
    key = str(name).strip().lower()
    if key not in ITEMS:
        raise ScenarioError(_fld(field_name, str(name)), f"unknown degradation {name!r}", _suggest(key))
    fld = _fld(field_name, key)
    if isinstance(level, str) and not level.strip():
        raise ScenarioError(fld, "no level given", f"write {key}=LEVEL: {ITEMS[key].help}")
    try:
        return ITEMS[key].apply(model, fld, level)
    except ScenarioError as exc:
        if exc.field_name == fld:
            raise
        raise ScenarioError(fld, f"level {level!r}: {exc.problem}", f"{exc.fix} ({ITEMS[key].help})") from None


def degrade_from_table(table: Mapping[str, Any], *, field_name: str = "degrade",
                       base: CameraModel | None = None) -> CameraModel:
    """A :class:`CameraModel` from a TOML-style table: optional ``preset`` (text as in
    :func:`parse_degrade`, e.g. "harsh" or "mild,jpeg=50"), then one key per item (levels as
    numbers or text; ``motion_blur`` needs a unit, e.g. "5ms")."""
    if not isinstance(table, Mapping):
        raise ScenarioError(field_name, f"expected a table, got {table!r}", f"write it as a [{field_name}] table")
    model = base if base is not None else CameraModel()
    if table.get("preset") is not None:
        model = parse_degrade(table["preset"], base=model, field_name=f"{field_name}.preset")
    for key, level in table.items():
        if key == "preset" or level is None:
            continue
        if key not in ITEMS:
            raise ScenarioError(f"{field_name}.{key}", "unknown key", _suggest(str(key)) + ", or preset")
        if isinstance(level, bool):
            raise ScenarioError(f"{field_name}.{key}", f"expected a level, got {level!r}",
                                f"write {key} = LEVEL: {ITEMS[key].help}")
        model = apply_item(model, key, level, field_name=field_name)
    return model


def resolve_texture_path(level: str, folder: Path) -> str:
    """A relative image path for ``texture`` resolved against ``folder`` (scenario files)."""
    p = Path(level).expanduser()
    if (p.suffix or "/" in level) and not p.is_absolute():
        return str((folder / p).resolve())
    return level


PRESETS: dict[str, CameraModel] = {k: _apply_items(CameraModel(), v, f"preset {k}") for k, v in PRESET_TEXT.items()}
"""The presets as :class:`CameraModel` objects (``clean``, ``mild``, ``harsh``)."""
