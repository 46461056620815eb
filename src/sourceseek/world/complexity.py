"""Per-frame complexity measures: what makes a frame hard for a detector.

These are stored in the dataset manifest, so that the Environmental Complexity Adapter can
be trained and checked against them. All are computed from the renderer's own layers (no
detector involved):

* ``noise_std``, ``salt_pepper``, ``blur_sigma_px``, ``brightness``, ``contrast``: the
  disturbance settings of the frame (:class:`NoiseSpec` units, the legacy noise); NaN when the
  camera has a camera model with an effect other than occlusion bubbles
  (:attr:`~sourceseek.world.camera_model.CameraModel.has_image_effects`): its blur, noise, light, haze, glare
  and JPEG are not described in these units, and a camera model excludes the legacy noise;
* ``occluded_fraction``: coverage-weighted mean occlusion opacity over the robot's
  footprint, sum(c * a_occ) / sum(c), 0 (clear) .. 1 (behind fully opaque bubbles);
* ``n_bubbles``: occlusion bubbles visible in the frame;
* ``texture_energy_local`` / ``texture_energy_global``: mean squared luminance gradient of
  the static layer (background + obstacle + source; luminance in 0..1, gradient per *map*
  pixel by central differences) in a square window of half-width 3 x robot.size_px around
  p / over the whole image;
* ``robot_contrast``: coverage-weighted mean RGB distance between the clean frame and the
  static layer over the robot footprint, divided by 255 * sqrt(3) (0..1);
* ``score``: a single heuristic in [0, 1): 1 - exp(-(noise_std / 20 + 10 salt_pepper +
  blur_sigma_px + 3 occluded_fraction + 20 texture_energy_local + |brightness| / 100 +
  |ln contrast|)). It is a documented convenience, not a measured difficulty; NaN (not computed)
  under a camera model with effects other than occlusion bubbles, whose degradations it cannot count.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np

from .disturbances import NoiseSpec
from .render import Camera

__all__ = ["FrameComplexity", "frame_complexity", "texture_energy_map"]


@dataclass(frozen=True)
class FrameComplexity:
    noise_std: float
    salt_pepper: float
    blur_sigma_px: float
    brightness: float
    contrast: float
    occluded_fraction: float
    n_bubbles: int
    texture_energy_local: float
    texture_energy_global: float
    robot_contrast: float
    score: float

    def as_dict(self) -> dict:
        return asdict(self)


def texture_energy_map(camera: Camera) -> np.ndarray:
    """(H, W) squared luminance gradient (per map px, luminance 0..1) of the static layer; cached."""
    cached = getattr(camera, "_texture_energy_cache", None)
    if cached is not None:
        return cached
    lum = camera.static_layer.astype(np.float64) @ np.array([0.299, 0.587, 0.114]) / 255.0
    gy, gx = np.gradient(lum)
    e = (gx * gx + gy * gy) * (camera.scale ** 2)
    # summed-area table for fast window means
    sat = np.zeros((e.shape[0] + 1, e.shape[1] + 1))
    sat[1:, 1:] = e.cumsum(0).cumsum(1)
    camera._texture_energy_cache = e
    camera._texture_energy_sat = sat
    return e


def _window_mean(camera: Camera, x: float, y: float, half_px: float) -> float:
    texture_energy_map(camera)
    sat = camera._texture_energy_sat
    s = camera.scale
    i0 = max(0, int(math.floor((y - half_px) * s)))
    i1 = min(camera.height, int(math.ceil((y + half_px) * s)))
    j0 = max(0, int(math.floor((x - half_px) * s)))
    j1 = min(camera.width, int(math.ceil((x + half_px) * s)))
    area = (i1 - i0) * (j1 - j0)
    if area <= 0:
        return 0.0
    tot = sat[i1, j1] - sat[i0, j1] - sat[i1, j0] + sat[i0, j0]
    return float(tot / area)


def frame_complexity(camera: Camera, p_px, frame_index: int = 0, *, noise: NoiseSpec | None = None,
                     clean_image: np.ndarray | None = None) -> FrameComplexity:
    """Complexity measures of the frame ``camera.render(p_px, frame_index)``.

    ``noise`` overrides the camera's noise spec (the dataset exporter applies per-image
    noise itself); ``clean_image`` may pass the already rendered noise-free frame. Under a camera model with
    effects other than occlusion bubbles the noise settings and the score are NaN (see the module doc)."""
    x, y = camera._check_p(p_px)
    nz = noise if noise is not None else (camera.noise or NoiseSpec())
    cov = camera.robot_coverage((x, y))
    csum = float(cov.sum())
    occ = camera.occlusion_alpha(frame_index)
    occluded = 0.0 if occ is None or csum == 0 else float((cov * occ).sum() / csum)
    n_bub = len(camera.bubbles(frame_index))
    tex_local = _window_mean(camera, x, y, 3.0 * camera.sprite.size_px)
    tex_global = float(texture_energy_map(camera).mean())
    if clean_image is None:
        clean_image = camera.render((x, y), frame_index, disturbed=False)
    diff = np.sqrt(((clean_image.astype(np.float64) - camera.static_layer.astype(np.float64)) ** 2).sum(axis=2))
    contrast = 0.0 if csum == 0 else float((diff * cov).sum() / csum / (255.0 * math.sqrt(3.0)))
    if camera.degrade is not None and camera.degrade.has_image_effects:  # not computed: see the module doc
        settings, score = dict.fromkeys(("noise_std", "salt_pepper", "blur_sigma_px", "brightness", "contrast"),
                                        math.nan), math.nan
    else:
        settings = dict(noise_std=nz.gaussian_std, salt_pepper=nz.salt_pepper, blur_sigma_px=nz.blur_sigma_px,
                        brightness=nz.brightness, contrast=nz.contrast)
        score = 1.0 - math.exp(-(nz.gaussian_std / 20.0 + 10.0 * nz.salt_pepper + nz.blur_sigma_px + 3.0 * occluded
                                 + 20.0 * tex_local + abs(nz.brightness) / 100.0 + abs(math.log(nz.contrast))))
    return FrameComplexity(**settings, occluded_fraction=occluded, n_bubbles=n_bub, texture_energy_local=tex_local,
                           texture_energy_global=tex_global, robot_contrast=contrast, score=score)
