"""The camera: theta = h(p), an RGB image of the map with the robot drawn sub-pixel.

Coordinates: map pixels, origin at the top-left corner of the map, x right, y down; the
render pixel (row i, column j) covers map area [j/s, (j+1)/s) x [i/s, (i+1)/s) for render
scale s, so its centre is ((j + 0.5)/s, (i + 0.5)/s).

What is drawn (see docs/world.md):

* the background (shipped name, file or array; crop/resize rule in :mod:`.background`);
* the obstacle disc, dark grey (RGB 30, 30, 34) at 90 % opacity;
* the source region, a translucent red disc (RGB 230, 40, 40) at 35 % opacity with an
  opaque-ish red rim (0.5 map px wide);
* the robot: a ship seen from above, a capsule (stadium) hull of length ``robot.size_px``
  and beam ``robot.size_px / 2`` along x, white, with a black outline 0.5 map px wide and a
  red deck-house disc in the middle. The shape is point-symmetric about p, so the centroid of
  its drawn footprint is p. Every edge is anti-aliased by the signed-distance ramp
  ``alpha = clip(0.5 - d * s, 0, 1)`` (d = signed distance in map px, s = render scale), so
  the image changes continuously with p (no snapping to the pixel grid).

The static layer (background + obstacle + source) is built once per :class:`Camera`; each
frame only composites the robot's small neighbourhood, then occlusions and noise if asked.
``render`` is a pure function of (scenario, background, scale, specs, seed, p, frame_index,
velocity). With a :class:`~sourceseek.world.camera_model.CameraModel` (``degrade=``) the frame
goes through the camera model's pipeline (:mod:`.camera_pipeline`) instead of the legacy
``noise`` path.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .background import load_background
from .disturbances import Bubble, NoiseSpec, OcclusionSpec, apply_noise, bubbles_at, is_whole_number, noise_rng
from .scenario import Scenario, ScenarioError
from ..units import PX_PER_UNIT

__all__ = ["Camera", "SpriteGeometry", "render_frames", "write_preview", "OBSTACLE_RGB", "SOURCE_RGB"]

OBSTACLE_RGB = (30.0, 30.0, 34.0)
OBSTACLE_OPACITY = 0.9
SOURCE_RGB = (230.0, 40.0, 40.0)
SOURCE_OPACITY = 0.35
SOURCE_RIM_OPACITY = 0.8
SOURCE_RIM_PX = 0.5
HULL_RGB = np.array([255.0, 255.0, 255.0], dtype=np.float32)
OUTLINE_RGB = np.array([0.0, 0.0, 0.0], dtype=np.float32)
DECK_RGB = np.array([220.0, 20.0, 20.0], dtype=np.float32)


@dataclass(frozen=True)
class SpriteGeometry:
    """The robot sprite, in map pixels. The hull is a capsule: segment from (-half_len, 0) to
    (+half_len, 0) dilated by ``beam_radius``; the outline adds ``outline`` around it."""

    size_px: float

    @property
    def beam_radius(self) -> float:
        return 0.25 * self.size_px

    @property
    def half_len(self) -> float:
        return 0.5 * self.size_px - self.beam_radius

    @property
    def outline(self) -> float:
        return min(0.5, 0.15 * self.size_px)

    @property
    def deck_radius(self) -> float:
        return 0.45 * self.beam_radius

    @property
    def box_wh(self) -> tuple[float, float]:
        """Label box (width, height) in map px: the sprite's full extent including the outline."""
        return (self.size_px + 2 * self.outline, 2 * (self.beam_radius + self.outline))


def _disc_alpha(xc: np.ndarray, yc: np.ndarray, cx: float, cy: float, r: float, scale: float) -> np.ndarray:
    d = np.sqrt((xc - cx) ** 2 + (yc - cy) ** 2) - r
    return np.clip(0.5 - d * scale, 0.0, 1.0)


class Camera:
    """Renders the scene for a scenario.

    Parameters (keyword-only after ``scenario``):
      background: a shipped name (see :func:`list_backgrounds`), an image path, or an array;
        default ``scenario.world.background``.
      scale: integer render scale (render pixels per map pixel, 1..16).
      occlusion: :class:`OcclusionSpec` or None (off: byte-identical to the clean render).
      noise: :class:`NoiseSpec` or None (off).
      seed: seeds the occlusion bubbles and the noise (with ``frame_index``).
      degrade: a :class:`~sourceseek.world.camera_model.CameraModel` (motion blur, defocus, sensor
        noise, light, haze, glare, JPEG, regions; see :func:`~sourceseek.world.parse_degrade`), or
        None. Not combinable with the legacy ``noise``; its ``occlusion`` (if any) is the camera's.
    """

    SPRITE_RGB = (OUTLINE_RGB, HULL_RGB, DECK_RGB)  # the robot sprite's layers, outermost first

    def __init__(self, scenario: Scenario, *, background=None, scale: int = 2,
                 occlusion: OcclusionSpec | None = None, noise: NoiseSpec | None = None, seed: int = 0,
                 degrade=None):
        from .camera_model import CameraModel

        if not isinstance(scenario, Scenario):
            raise ScenarioError("scenario", f"expected a Scenario, got {type(scenario).__name__}",
                                "pass sourceseek.world.paper_scenario() or load_scenario(path)")
        if not is_whole_number(scale) or not 1 <= int(scale) <= 16:
            raise ScenarioError("scale", f"must be an integer in 1..16, got {scale!r}", "use 1, 2, 3 or 4")
        if occlusion is not None and not isinstance(occlusion, OcclusionSpec):
            raise ScenarioError("occlusion", f"expected an OcclusionSpec or None, got {occlusion!r}",
                                "pass OcclusionSpec(count=..., radius_px=..., opacity=...)")
        if noise is not None and not isinstance(noise, NoiseSpec):
            raise ScenarioError("noise", f"expected a NoiseSpec or None, got {noise!r}",
                                "pass NoiseSpec(gaussian_std=...)")
        if not is_whole_number(seed):
            raise ScenarioError("seed", f"must be an integer, got {seed!r}", "pass an integer seed")
        if degrade is not None and not isinstance(degrade, CameraModel):
            raise ScenarioError("degrade", f"expected a CameraModel or None, got {degrade!r}",
                                'pass sourceseek.world.parse_degrade("harsh") or a CameraModel(...)')
        if degrade is not None and degrade.is_identity:
            degrade = None
        if degrade is not None and noise is not None and not noise.is_identity:
            raise ScenarioError("noise", "the legacy NoiseSpec and a camera model (degrade) are both set",
                                "use the camera model's sensor noise (e.g. noise=20 in --degrade) and drop "
                                "noise= / [world] noise_std, salt_pepper, blur_sigma_px")
        if degrade is not None and degrade.occlusion_active:
            if occlusion is not None and occlusion.is_active and occlusion != degrade.occlusion:
                raise ScenarioError("occlusion", "occlusion bubbles are set both in the camera model and "
                                    "separately, differently", "set them in one place only")
            occlusion = degrade.occlusion
        self.degrade = degrade
        self._pipeline = None
        self.dither_speed_px_s = float(scenario.controller.a * scenario.controller.omega * PX_PER_UNIT)
        self.scenario = scenario
        self.scale = int(scale)
        self.seed = int(seed)
        self.occlusion = occlusion if (occlusion is not None and occlusion.is_active) else None
        self.noise = noise if (noise is not None and not noise.is_identity) else None
        self.map_width = float(scenario.map.width)
        self.map_height = float(scenario.map.height)
        w_r, h_r = self.map_width * self.scale, self.map_height * self.scale
        if abs(w_r - round(w_r)) > 1e-9 or abs(h_r - round(h_r)) > 1e-9:
            raise ScenarioError("map.width", f"map {self.map_width:g} x {self.map_height:g} px times scale "
                                f"{self.scale} is not a whole number of pixels", "use integer map sizes")
        self.width = int(round(w_r))
        self.height = int(round(h_r))
        self.background = scenario.world.background if background is None else background
        self.background_name = (self.background if isinstance(self.background, str)
                                else str(self.background) if not isinstance(self.background, np.ndarray)
                                else "<array>")
        self.sprite = SpriteGeometry(float(scenario.robot.size_px))
        bg = load_background(self.background, self.width, self.height)
        self.background_rgb = bg  # read-only uint8, no obstacle/source
        self._static_f = self._build_static(bg.astype(np.float32))
        self._static_u8 = (np.clip(self._static_f, 0, 255) + 0.5).astype(np.uint8)
        self._static_u8.setflags(write=False)
        # pixel-centre coordinates (map px) of each render row / column
        self._xc = (np.arange(self.width, dtype=np.float64) + 0.5) / self.scale
        self._yc = (np.arange(self.height, dtype=np.float64) + 0.5) / self.scale
        s = self.sprite
        self._reach = s.half_len + s.beam_radius + s.outline + 1.0 / self.scale  # map px

    @classmethod
    def from_scenario(cls, scenario: Scenario, *, scale: int = 2, seed: int | None = None,
                      background=None) -> "Camera":
        """A camera configured by the scenario's ``[world]`` section: its background, its
        occlusion bubbles (if ``world.occlusion``) and its noise (``noise_std``,
        ``salt_pepper``, ``blur_sigma_px``) and its camera model (the ``[degrade]`` table).
        ``seed`` defaults to ``sim.seed``."""
        w = scenario.world
        degrade = scenario.degrade.model
        occ = None
        if w.occlusion:
            occ = OcclusionSpec(count=w.occlusion_count, radius_px=w.occlusion_radius_px,
                                opacity=w.occlusion_opacity, speed_px_per_frame=w.occlusion_speed_px_per_frame)
        noise = NoiseSpec(gaussian_std=w.noise_std, salt_pepper=w.salt_pepper, blur_sigma_px=w.blur_sigma_px)
        if degrade.occlusion_active and occ is not None:
            occ = None  # the [degrade] table's bubbles win over [world] occlusion = true
        return cls(scenario, background=background, scale=scale, occlusion=occ, noise=noise,
                   seed=scenario.sim.seed if seed is None else seed, degrade=degrade)

    # ------------------------------------------------------------------ properties
    @property
    def image_shape(self) -> tuple[int, int, int]:
        """(H * scale, W * scale, 3)."""
        return (self.height, self.width, 3)

    @property
    def static_layer(self) -> np.ndarray:
        """Background + obstacles + source (uint8, read-only): the render with no robot and no disturbances."""
        return self._static_u8

    @property
    def exposure_s(self) -> float:
        """Exposure time (s) of the camera model's motion blur (0 without)."""
        return 0.0 if self.degrade is None else self.degrade.motion_blur.exposure_s

    @property
    def label_delay_s(self) -> float:
        """How late the frame's label is (s): the label is the robot's position at mid-exposure,
        ``exposure_s / 2`` before the shutter closes. A loop that takes the frame at t sees p(t - delay)."""
        return 0.5 * self.exposure_s

    def mid_exposure_px(self, p_end_px, velocity_px_s) -> tuple[float, float]:
        """The mid-exposure position (the label) of an exposure that ends at ``p_end_px`` with
        constant velocity ``velocity_px_s`` (map px/s): p_end - v * exposure / 2."""
        v = self._check_v(velocity_px_s)
        return (float(p_end_px[0]) - v[0] * self.label_delay_s, float(p_end_px[1]) - v[1] * self.label_delay_s)

    @property
    def label_box_wh_px(self) -> tuple[float, float]:
        """Label box (width, height) in map px (fixed: the sprite's full extent)."""
        return self.sprite.box_wh

    # ------------------------------------------------------------------ static layer
    def _build_static(self, img: np.ndarray) -> np.ndarray:
        sc = self.scenario
        xc = (np.arange(self.width) + 0.5) / self.scale
        yc = (np.arange(self.height) + 0.5) / self.scale
        X, Y = np.meshgrid(xc, yc)
        for o in sc.obstacles:  # every rock is scene: drawn into the static layer, in file order
            (ox, oy), orad = o.center, o.radius
            a = OBSTACLE_OPACITY * _disc_alpha(X, Y, ox, oy, orad, self.scale)
            img = img * (1 - a[..., None]) + np.asarray(OBSTACLE_RGB, np.float32) * a[..., None]
        (sx, sy), srad = sc.source.center, sc.source.radius
        fill = _disc_alpha(X, Y, sx, sy, srad, self.scale)
        inner = _disc_alpha(X, Y, sx, sy, srad - SOURCE_RIM_PX, self.scale)
        a = SOURCE_OPACITY * inner + SOURCE_RIM_OPACITY * (fill - inner)
        img = img * (1 - a[..., None]) + np.asarray(SOURCE_RGB, np.float32) * a[..., None]
        return img.astype(np.float32)

    # ------------------------------------------------------------------ robot
    def _check_p(self, p_px) -> tuple[float, float]:
        try:
            x, y = float(p_px[0]), float(p_px[1])
        except (TypeError, ValueError, IndexError):
            raise ScenarioError("p_px", f"expected a position (x, y) in map pixels, got {p_px!r}",
                                "pass a pair of numbers") from None
        if not (math.isfinite(x) and math.isfinite(y)):
            raise ScenarioError("p_px", f"position must be finite, got ({x}, {y})", "pass a finite position")
        if not (0.0 <= x <= self.map_width and 0.0 <= y <= self.map_height):
            raise ScenarioError("p_px", f"robot position ({x:g}, {y:g}) is outside the "
                                f"{self.map_width:g} x {self.map_height:g} px map",
                                "use 0 <= x <= map.width and 0 <= y <= map.height (map pixels)")
        return x, y

    def _patch_bounds(self, x: float, y: float):
        s = self.scale
        r = self._reach
        j0 = max(0, int(math.floor((x - r) * s)))
        j1 = min(self.width, int(math.ceil((x + r) * s)) + 1)
        i0 = max(0, int(math.floor((y - r) * s)))
        i1 = min(self.height, int(math.ceil((y + r) * s)) + 1)
        return i0, i1, j0, j1

    def sprite_alphas(self, x: float, y: float, i0: int, i1: int, j0: int, j1: int):
        """Coverage (outline, hull, deck) of the robot on the render-pixel patch [i0:i1, j0:j1]."""
        g = self.sprite
        s = self.scale
        dx = self._xc[j0:j1][None, :] - x
        dy = self._yc[i0:i1][:, None] - y
        ex = np.maximum(np.abs(dx) - g.half_len, 0.0)
        d_seg = np.sqrt(ex * ex + dy * dy)  # distance to the hull's spine segment
        a_out = np.clip(0.5 - (d_seg - g.beam_radius - g.outline) * s, 0.0, 1.0)
        a_hull = np.clip(0.5 - (d_seg - g.beam_radius) * s, 0.0, 1.0)
        d_c = np.sqrt(dx * dx + dy * dy)
        a_deck = np.clip(0.5 - (d_c - g.deck_radius) * s, 0.0, 1.0)
        return a_out, a_hull, a_deck

    def robot_coverage(self, p_px) -> np.ndarray:
        """Full-image (H, W) float coverage of the robot footprint (outline included), 0..1."""
        x, y = self._check_p(p_px)
        out = np.zeros((self.height, self.width), dtype=np.float64)
        i0, i1, j0, j1 = self._patch_bounds(x, y)
        out[i0:i1, j0:j1] = self.sprite_alphas(x, y, i0, i1, j0, j1)[0]
        return out

    # ------------------------------------------------------------------ frame
    def bubbles(self, frame_index: int = 0) -> list[Bubble]:
        """Occlusion bubbles visible at this frame (map px); empty when occlusion is off."""
        return bubbles_at(self.occlusion, self.seed, frame_index, self.map_width, self.map_height)

    def occlusion_alpha(self, frame_index: int = 0) -> np.ndarray | None:
        """Total occlusion opacity (H, W) at this frame, 1 - prod(1 - a_j); None when off."""
        bubbles = self.bubbles(frame_index)
        if self.occlusion is None:
            return None
        keep = np.ones((self.height, self.width), dtype=np.float64)
        for b in bubbles:
            sl, a = self._bubble_alpha(b)
            if sl is not None:
                keep[sl] *= 1.0 - a
        return 1.0 - keep

    def _bubble_alpha(self, b: Bubble):
        s = self.scale
        r = b.radius + 1.0 / s
        j0 = max(0, int(math.floor((b.x - r) * s)))
        j1 = min(self.width, int(math.ceil((b.x + r) * s)) + 1)
        i0 = max(0, int(math.floor((b.y - r) * s)))
        i1 = min(self.height, int(math.ceil((b.y + r) * s)) + 1)
        if j0 >= j1 or i0 >= i1:
            return None, None
        dx = self._xc[j0:j1][None, :] - b.x
        dy = self._yc[i0:i1][:, None] - b.y
        a = b.opacity * np.clip(0.5 - (np.sqrt(dx * dx + dy * dy) - b.radius) * s, 0.0, 1.0)
        return (slice(i0, i1), slice(j0, j1)), a

    def _check_v(self, v) -> tuple[float, float]:
        try:
            vx, vy = float(v[0]), float(v[1])
        except (TypeError, ValueError, IndexError):
            raise ScenarioError("velocity_px_s", f"expected a velocity (vx, vy) in map px/s, got {v!r}",
                                "pass a pair of numbers") from None
        if not (math.isfinite(vx) and math.isfinite(vy)):
            raise ScenarioError("velocity_px_s", f"velocity must be finite, got ({vx}, {vy})", "pass finite numbers")
        return vx, vy

    def pipeline(self):
        """The camera model's :class:`~sourceseek.world.camera_pipeline.DegradedRenderer` (built on
        first use; None without a camera model)."""
        if self.degrade is None:
            return None
        if self._pipeline is None:
            from .camera_pipeline import DegradedRenderer

            self._pipeline = DegradedRenderer(self, self.degrade, self.seed)
        return self._pipeline

    def render(self, p_px, frame_index: int = 0, *, disturbed: bool = True, velocity_px_s=None) -> np.ndarray:
        """The camera image (H*scale, W*scale, 3) uint8 RGB with the robot at ``p_px`` (map px).
        ``p_px=None`` renders the scene without the robot; ``disturbed=False`` skips the
        occlusions, noise and camera model (the clean frame).

        With motion blur, ``p_px`` is the position at **mid-exposure** (the label) and the robot
        is drawn time-averaged over p + v * t, t in [-T/2, T/2] (T = ``exposure_s``) for the
        velocity ``velocity_px_s`` (map px/s); without one, the motion blur's speed (default the
        dither's a*omega) in a direction drawn from (seed, frame). See :meth:`render_path`."""
        if disturbed and self.degrade is not None:
            pipe = self.pipeline()
            if p_px is None:
                return pipe.render(None, int(frame_index))
            x, y = self._check_p(p_px)
            v = (pipe.default_velocity(int(frame_index)) if velocity_px_s is None
                 else self._check_v(velocity_px_s))
            return pipe.render_at(x, y, v, int(frame_index))
        if velocity_px_s is not None:
            self._check_v(velocity_px_s)
        img = self._static_u8.copy()
        if p_px is not None:
            x, y = self._check_p(p_px)
            i0, i1, j0, j1 = self._patch_bounds(x, y)
            a_out, a_hull, a_deck = self.sprite_alphas(x, y, i0, i1, j0, j1)
            patch = self._static_f[i0:i1, j0:j1]
            a_out = a_out[..., None]
            a_hull = a_hull[..., None]
            a_deck = a_deck[..., None]
            patch = patch + (OUTLINE_RGB - patch) * a_out
            patch = patch + (HULL_RGB - patch) * a_hull
            patch = patch + (DECK_RGB - patch) * a_deck
            img[i0:i1, j0:j1] = (patch + 0.5).astype(np.uint8)
        if not disturbed or (self.occlusion is None and self.noise is None):
            return img
        return self._disturb(img, int(frame_index))

    def _pipeline_request(self, p_px, frame_index, velocity_px_s):
        """(pipeline, exposure samples or None, frame index) of one camera-model frame, as :meth:`render` draws it."""
        pipe = self.pipeline()
        k = int(frame_index)
        if p_px is None:
            return pipe, None, k
        x, y = self._check_p(p_px)
        vx, vy = pipe.default_velocity(k) if velocity_px_s is None else self._check_v(velocity_px_s)
        return pipe, pipe._sample_list(x, y, float(vx), float(vy)), k

    def render_many(self, positions, frame_indices, velocities_px_s=None) -> np.ndarray:
        """The frames ``render(positions[n], frame_indices[n], velocity_px_s=velocities_px_s[n])``
        as one (N, H, W, 3) uint8 array, the same pixels (tested byte for byte). With a camera model
        the frames are rendered as a batch (:meth:`~sourceseek.world.camera_pipeline.DegradedRenderer.render_many`:
        the bubbles, the sensor noise, quantisation and JPEG of all frames' changed blocks and the
        background in a few calls per chunk of frames), ~1.7x the single-frame rate with everything
        on (benchmarks/RESULTS.md); without one, frame by frame. A position may be None (no robot); ``velocities_px_s``
        None (or a None entry) takes the default velocity, as :meth:`render`."""
        n = len(positions)
        if len(frame_indices) != n or (velocities_px_s is not None and len(velocities_px_s) != n):
            raise ScenarioError("frame_indices", f"{n} positions but {len(frame_indices)} frame indices"
                                + ("" if velocities_px_s is None else f" and {len(velocities_px_s)} velocities"),
                                "pass one frame index (and velocity) per position")
        vs = [None] * n if velocities_px_s is None else velocities_px_s
        if self.degrade is None:
            out = np.empty((n,) + self.image_shape, np.uint8)
            for m in range(n):
                out[m] = self.render(positions[m], frame_indices[m], velocity_px_s=vs[m])
            return out
        reqs = [self._pipeline_request(positions[m], frame_indices[m], vs[m])[1:] for m in range(n)]
        return self.pipeline().render_many(reqs)

    def render_path(self, path_px, frame_index: int = 0) -> tuple[np.ndarray, tuple[float, float]]:
        """The frame of a robot that moves along ``path_px`` (K, 2) during the exposure, the K
        points taken at equal time steps from shutter open to close: ``(image, label_px)`` with
        the label the mid-exposure position (linear interpolation at the middle of the path).
        Needs a camera model (any; without motion blur the robot is drawn at the label)."""
        pipe = self.pipeline()
        if pipe is None:
            raise ScenarioError("degrade", "render_path needs a camera model", "pass degrade=parse_degrade(...)")
        try:
            path = np.asarray(path_px, dtype=np.float64).reshape(-1, 2)
        except (TypeError, ValueError):
            raise ScenarioError("path_px", f"expected (K, 2) positions in map px, got {path_px!r}",
                                "pass an array of shape (K, 2)") from None
        if len(path) < 1 or not np.all(np.isfinite(path)):
            raise ScenarioError("path_px", "expected at least one finite position", "pass an array of shape (K, 2)")
        tk = np.linspace(0.0, 1.0, len(path))
        label = (float(np.interp(0.5, tk, path[:, 0])), float(np.interp(0.5, tk, path[:, 1])))
        self._check_p(label)
        pts = np.asarray([label]) if self.exposure_s == 0 else pipe.path_samples(path)
        return pipe.render(pts, int(frame_index)), label

    def _disturb(self, img: np.ndarray, frame_index: int) -> np.ndarray:
        if self.noise is None:  # occlusion only: composite each bubble's patch in place
            for b in self.bubbles(frame_index):
                sl, a = self._bubble_alpha(b)
                if sl is None:
                    continue
                a = a[..., None].astype(np.float32)
                patch = img[sl].astype(np.float32)
                img[sl] = (patch + (np.float32(b.intensity) - patch) * a + 0.5).astype(np.uint8)
            return img
        f = img.astype(np.float32)
        if self.occlusion is not None:
            for b in self.bubbles(frame_index):
                sl, a = self._bubble_alpha(b)
                if sl is None:
                    continue
                a = a[..., None].astype(np.float32)
                f[sl] = f[sl] * (1.0 - a) + np.float32(b.intensity) * a
        if self.noise is not None:
            f = apply_noise(f, self.noise, noise_rng(self.seed, frame_index), self.scale)
        return (np.clip(f, 0.0, 255.0) + 0.5).astype(np.uint8)

    def __repr__(self) -> str:
        return (f"Camera(background={self.background_name!r}, scale={self.scale}, image_shape={self.image_shape}, "
                f"occlusion={self.occlusion!r}, noise={self.noise!r}, seed={self.seed}, "
                f"degrade={'None' if self.degrade is None else repr(self.degrade.to_text())})")


def render_frames(requests) -> list[np.ndarray]:
    """Frames of several cameras in one call (e.g. one per robot of a lockstep sweep):
    ``requests`` a sequence of (camera, p_px, frame_index, velocity_px_s or None); returns the
    frames (H, W, 3) uint8 in that order, each the pixels of ``camera.render(p_px, frame_index,
    velocity_px_s=...)`` (tested byte for byte). The camera-model frames go through the batch path
    (:func:`~sourceseek.world.camera_pipeline.render_requests`): the frames of cameras with the same
    image size rendered together in chunks (the motion-blur weights, the noise pass and one JPEG round
    trip per quality shared by all of them); cameras without a camera model render frame by frame."""
    from .camera_pipeline import render_requests

    out: list = [None] * len(requests)
    batch, where = [], []
    for n, (cam, p, k, v) in enumerate(requests):
        if cam.degrade is None:
            out[n] = cam.render(p, k, velocity_px_s=v)
        else:
            batch.append(cam._pipeline_request(p, k, v))
            where.append(n)
    for n, img in zip(where, render_requests(batch) if batch else []):
        out[n] = img
    return out


def write_preview(path, *, scale: int = 2, scenario: Scenario | None = None, columns: int = 2) -> None:
    """Write a PNG montage of every shipped background rendered with the scene and the robot at
    the scenario's start (atomic write)."""
    from pathlib import Path

    from PIL import Image

    from .background import list_backgrounds
    from .scenario import paper_scenario

    sc = paper_scenario() if scenario is None else scenario
    tiles = [Camera(sc, background=b, scale=scale).render(sc.robot.start) for b in list_backgrounds()]
    h, w = tiles[0].shape[:2]
    rows = -(-len(tiles) // columns)
    mont = np.full((rows * (h + 2), columns * (w + 2), 3), 255, np.uint8)
    for k, t in enumerate(tiles):
        r, c = divmod(k, columns)
        mont[r * (h + 2): r * (h + 2) + h, c * (w + 2): c * (w + 2) + w] = t
    from sourceseek.io import atomic_write_with

    path = Path(path)
    atomic_write_with(path, lambda tmp: Image.fromarray(mont).save(tmp, format="PNG"))
