"""sourceseek.world: the scene the camera sees.

* :mod:`.scenario` - the validated scenario (TOML) in map pixels;
* :mod:`.background` - shipped real-world backgrounds and user image files;
* :mod:`.render` - :class:`Camera`, theta = h(p), the robot drawn sub-pixel;
* :mod:`.disturbances` - :class:`NoiseSpec`, :class:`OcclusionSpec` (seeded, per frame);
* :mod:`.camera_model` - :class:`CameraModel` (motion blur, defocus, sensor noise, light, haze,
  glare, JPEG, regions), :func:`parse_degrade`, presets ``clean``/``mild``/``harsh``;
* :mod:`.complexity` - per-frame complexity measures;
* :mod:`.sampling` - robot positions over the free map and along trajectories;
* :mod:`.dataset` - YOLO-format dataset export (imported lazily: ``from sourceseek.world.dataset import export_dataset``).
"""

from .background import fit_to_map, list_backgrounds, load_background
from .complexity import FrameComplexity, frame_complexity
from .disturbances import NO_NOISE, Bubble, NoiseSpec, OcclusionSpec
from .camera_model import PRESETS, CameraModel, degrade_from_table, parse_degrade
from .render import Camera, SpriteGeometry, render_frames
from .sampling import free_map_positions, is_free, random_trajectories, sample_positions
from .scenario import Scenario, ScenarioError, load_scenario, paper_scenario

__all__ = [
    "Camera", "SpriteGeometry", "render_frames", "list_backgrounds", "load_background", "fit_to_map",
    "NoiseSpec", "OcclusionSpec", "Bubble", "NO_NOISE",
    "CameraModel", "PRESETS", "parse_degrade", "degrade_from_table",
    "FrameComplexity", "frame_complexity",
    "free_map_positions", "random_trajectories", "sample_positions", "is_free",
    "Scenario", "ScenarioError", "load_scenario", "paper_scenario",
]
