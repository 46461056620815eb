"""Sweep specifications: which closed-loop runs a ``sourceseek sweep`` makes.

A spec (TOML file or :func:`spec_from_flags`) names a base scenario, fixed loop options and
**axes**. Every axis is an *override* of one run's scenario or loop options; the runs are the
Cartesian product of the axes' values. An axis is either a grid (``values = [...]``) or a seeded
random draw (``random = N``)::

    [sweep]
    name = "random-starts"
    scenario = "my_scene.toml"    # optional, relative to this file; default: the paper's scene
    seed = 0                      # seeds every random axis (same seed -> same runs)
    t_final = 60.0                # optional horizon (s)
    baseline = "smooth"           # optional: the non-hybrid controller

    [options]                     # fixed loop options (LoopOptions fields) for every run
    detector = "hybrid"
    camera_rate_hz = 50

    [scenario]                    # fixed scenario overrides, "section.key" = value
    "controller.k" = 0.05

    [axes.start]                  # starts over the free map of each run's scene
    random = 1000
    min_gap_px = 5.0              # clearance outside the covering diamond and the source disc
    border_px = 2.0               # distance from the map's edge

    [axes.scene]                  # random valid scenes (obstacle and source centres and radii)
    random = 200
    obstacle_x_px = [30, 70]      # [lo, hi] uniform, or a number (fixed)
    obstacle_radius_px = [3, 8]
    max_redraws = 1000            # per scene; an invalid draw is rejected by the scenario checks

    [axes.detector]               # any LoopOptions field is an axis ...
    values = ["yolo", "hybrid"]
    [axes."controller.k"]         # ... and so is any scenario key "section.key"
    random = 5
    uniform = [0.03, 0.08]        # or log_uniform, integers = [lo, hi], choice = [...]

Axis names: ``start``, ``scene``, ``baseline`` ("hybrid" | "smooth"), ``degrade`` (camera-model text
applied on top of the scene's ``[degrade]`` table, as ``sourceseek run --degrade``, or a camera-condition
schedule ``"clean;8s=harsh;16s=clean"``: the run's camera changes along it, see below), every field of
:class:`sourceseek.closedloop.camera.LoopOptions` (``detector``, ``background``, ``occlusion``,
``camera_rate_hz``, ``seed``, ... and whatever options later issues add there, e.g. a loop
preset), and every key of the scenario TOML as ``section.key`` (controller gains, world and
camera keys). Unknown axes, empty axes, bad values (a grid's, the values a random axis draws, a scene axis's
fixed numbers) and scenes that can never be drawn are errors naming the field, raised before any run.

Each run is a plain JSON-able dict (:class:`RunSpec`): the full scenario (as its TOML dict), the
full loop options, the axis values and a stable ``run_id`` (hash of everything that determines
the result), so a rerun of the same spec yields the same ids and only missing runs are computed.
Unless the spec fixes ``options.seed`` or has a ``seed`` axis, each run gets its own renderer seed
derived from the sweep seed and its parameters (recorded in the row).

**Camera-condition schedules** (:mod:`sourceseek.world.camera_schedule`): a run's camera may change over
time, from a ``degrade`` value that is a schedule (``[axes.degrade] values = ["clean;8s=harsh;16s=clean"]``),
a ``"degrade.schedule"`` override or axis (the segments after the camera from 0 s, ``"8s=harsh"``) or the
scenario file's ``[degrade] schedule``. Such runs go through the standard loop
(:func:`~sourceseek.closedloop.camera.run_closed_loop`, which renders each frame with the segment active when
it is taken); the run id pins the schedule's canonical text, and the row gets per-segment columns
(:func:`~sourceseek.experiments.sweep_rows.segment_columns`). The fast loop (``[sweep] fast = true``) renders
one camera model per run and refuses a schedule (field ``sweep.fast``).
"""

from __future__ import annotations

import copy
import dataclasses
import hashlib
import itertools
import json
import math
import zlib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np

from ..world.scenario import Scenario, ScenarioError, load_scenario, paper_scenario

from .. import config
from ..errors import ConfigError
from ..io import read_toml_file
from ..loopconfig import drop_inactive_additions

__all__ = ["SweepSpecError", "Axis", "SweepSpec", "RunSpec", "load_spec", "spec_from_flags", "plan_runs",
           "SCENE_KEYS", "special_axes"]

SCENE_KEYS = ("obstacle_x_px", "obstacle_y_px", "obstacle_radius_px", "source_x_px", "source_y_px",
              "source_radius_px")
_RANDOM_KINDS = ("uniform", "log_uniform", "integers", "choice")
_SPECIAL = ("start", "scene", "baseline", "degrade")
FAST_KEYS = ("fast", "roi", "lockstep", "int8", "vector", "roi_px")  # [sweep] keys that select the fast loop (see sweep_fast)
ROI_DEFAULT_PX = 32  # the fast loop's ROI crop side (network-input px) when [sweep] roi_px is not given


def special_axes() -> tuple[str, ...]:
    return _SPECIAL


class SweepSpecError(ConfigError):
    """A sweep spec error naming its field (``axes.<name>...``, ``sweep.<key>``, ``options.<key>``)."""


def _loop_option_fields() -> dict[str, dataclasses.Field]:
    from ..closedloop.camera import LoopOptions

    return {f.name: f for f in dataclasses.fields(LoopOptions)}


def _section_keys(sc: Scenario) -> dict[str, set[str]]:
    return {s: {f.name for f in dataclasses.fields(getattr(sc, s)) if not f.name.startswith("_")}
            for s in sc.to_dict()}


def _scenario_keys(sc: Scenario) -> set[str]:
    return {f"{s}.{k}" for s, keys in _section_keys(sc).items() for k in keys}


def _stable_seed(*parts: Any) -> int:
    h = hashlib.sha256(json.dumps(parts, sort_keys=True, default=str).encode()).digest()
    return int.from_bytes(h[:4], "little") & 0x7FFFFFFF


def _axis_rng(seed: int, name: str, *extra: int) -> np.random.Generator:
    return np.random.default_rng([int(seed), zlib.crc32(name.encode()), *[int(e) for e in extra]])


@dataclass(frozen=True)
class Axis:
    """One axis: ``values`` (a grid) or ``random`` draws of ``draw`` (its settings)."""

    name: str
    values: tuple | None = None
    random: int | None = None
    draw: Mapping[str, Any] = field(default_factory=dict)

    @property
    def size(self) -> int:
        return len(self.values) if self.values is not None else int(self.random or 0)


@dataclass(frozen=True)
class SweepSpec:
    """A validated sweep: base scenario, fixed options and overrides, axes, seed, horizon."""

    name: str
    scenario: Scenario
    options: Mapping[str, Any]
    scenario_overrides: Mapping[str, Any]
    axes: tuple[Axis, ...]
    seed: int = 0
    t_final: float | None = None
    baseline: str | None = None
    fast: Mapping[str, Any] = field(default_factory=dict)
    origin: str = "<flags>"

    @property
    def n_runs(self) -> int:
        return math.prod(a.size for a in self.axes) if self.axes else 1


@dataclass(frozen=True)
class RunSpec:
    """One run: every parameter, JSON-able. ``axes`` holds this run's value of each axis."""

    run_id: str
    index: int
    scenario: Mapping[str, Any]
    options: Mapping[str, Any]
    axes: Mapping[str, Any]
    baseline: str | None
    t_final: float | None
    fast: Mapping[str, Any]
    scene_redraws: int = 0
    models: str | None = None
    """:func:`models_fingerprint` of the model files when the sweep was planned (part of ``run_id``); a worker
    checks it before the run (:func:`check_models_unchanged`)."""

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)


# --------------------------------------------------------------------------- parsing


def _check_axis(name: str, table: Any, sc: Scenario) -> Axis:
    where = f"axes.{name}"
    option_fields = _loop_option_fields()
    if name not in _SPECIAL and name not in option_fields and name not in _scenario_keys(sc):
        opts = ", ".join(sorted(option_fields))
        raise SweepSpecError(where, f"unknown axis {name!r}",
                             f"use start, scene, baseline, degrade, a loop option ({opts}) or a scenario key "
                             f"'section.key' (e.g. controller.k, world.occlusion_count, degrade.jpeg)")
    if not isinstance(table, Mapping):
        raise SweepSpecError(where, f"expected a table, got {table!r}",
                             f"write [axes.{name}] with values = [...] or random = N")
    has_values, has_random = "values" in table, "random" in table
    if has_values == has_random:
        raise SweepSpecError(where, "give exactly one of values = [...] (a grid) or random = N (seeded draws)",
                             f"e.g. [axes.{name}] values = [...]")
    if name == "scene" and has_values:
        raise SweepSpecError(f"{where}.values", "scenes are drawn at random",
                             "use random = N with [lo, hi] ranges for " + ", ".join(SCENE_KEYS)
                             + " (or a [scenario] override / a scenario file for one fixed scene)")
    if has_values:
        vals = table["values"]
        if not isinstance(vals, list):
            raise SweepSpecError(f"{where}.values", f"expected a list, got {vals!r}", "write values = [a, b, ...]")
        if not vals:
            raise SweepSpecError(f"{where}.values", "the axis is empty (no values)",
                                 "give at least one value or remove the axis")
        extra = set(table) - {"values"}
        if extra:
            raise SweepSpecError(f"{where}.{sorted(extra)[0]}", "unknown key for a grid axis", "use only values")
        if name == "start":
            for i, v in enumerate(vals):
                if not (isinstance(v, list) and len(v) == 2 and all(isinstance(c, (int, float)) for c in v)):
                    raise SweepSpecError(f"{where}.values[{i}]", f"expected a start [x, y] in px, got {v!r}",
                                         "write values = [[25, 5], [10, 30]]")
            vals = [tuple(float(c) for c in v) for v in vals]
        return Axis(name, values=tuple(vals))
    n = table["random"]
    if isinstance(n, bool) or not isinstance(n, int):
        raise SweepSpecError(f"{where}.random", f"expected an integer number of draws, got {n!r}", "write random = 100")
    if n < 1:
        raise SweepSpecError(f"{where}.random", f"the axis is empty ({n} draws)", "give random >= 1 or remove the axis")
    draw = {k: v for k, v in table.items() if k != "random"}
    if name == "start":
        allowed = {"min_gap_px", "border_px"}
    elif name == "scene":
        allowed = set(SCENE_KEYS) | {"max_redraws"}
    else:
        allowed = set(_RANDOM_KINDS)
        kinds = [k for k in draw if k in _RANDOM_KINDS]
        if name == "seed" and not kinds:
            draw["integers"] = [0, 2**31 - 1]
            kinds = ["integers"]
        if len(kinds) != 1:
            raise SweepSpecError(where, "a random axis needs exactly one of " + ", ".join(_RANDOM_KINDS),
                                 f"e.g. [axes.{name}] random = 10, uniform = [lo, hi]")
        kind = kinds[0]
        spec = draw[kind]
        if kind == "choice":
            if not (isinstance(spec, list) and spec):
                raise SweepSpecError(f"{where}.choice", "the axis is empty (no choices)", "write choice = [a, b]")
        else:
            _range(f"{where}.{kind}", spec, positive=(kind == "log_uniform"))
    bad = set(draw) - allowed
    if bad:
        raise SweepSpecError(f"{where}.{sorted(bad)[0]}", "unknown key", f"use only {', '.join(sorted(allowed))}")
    if name == "scene":
        for k in SCENE_KEYS:
            if k in draw:
                v = draw[k]
                if isinstance(v, (int, float)) and not isinstance(v, bool):  # one fixed value
                    if not math.isfinite(v):
                        raise SweepSpecError(f"{where}.{k}", f"must be a finite number of px, got {v!r}",
                                             f"write a number or a range [lo, hi], e.g. {k} = [3, 8]")
                    if k.endswith("radius_px") and v <= 0:
                        raise SweepSpecError(f"{where}.{k}", f"must be > 0 px, got {v!r}", "use a positive radius")
                    continue
                _range(f"{where}.{k}", v, positive=k.endswith("radius_px"))
        mr = draw.get("max_redraws", 1000)
        if isinstance(mr, bool) or not isinstance(mr, int) or mr < 0:
            raise SweepSpecError(f"{where}.max_redraws", f"expected an integer >= 0, got {mr!r}", "write e.g. 1000")
    for k in ("min_gap_px", "border_px"):
        if k in draw and not (isinstance(draw[k], (int, float)) and not isinstance(draw[k], bool) and draw[k] >= 0):
            raise SweepSpecError(f"{where}.{k}", f"expected a distance >= 0 px, got {draw[k]!r}", "write e.g. 5.0")
    return Axis(name, random=int(n), draw=draw)


def _range(where: str, spec: Any, *, positive: bool = False) -> tuple[float, float]:
    ok = isinstance(spec, list) and len(spec) == 2 and all(
        isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) for v in spec)
    if not ok:
        raise SweepSpecError(where, f"expected a range [lo, hi], got {spec!r}", "write [lo, hi] with numbers")
    lo, hi = float(spec[0]), float(spec[1])
    if lo > hi:
        raise SweepSpecError(where, f"the range is empty (lo {lo:g} > hi {hi:g})", "write [lo, hi] with lo <= hi")
    if positive and lo <= 0:
        raise SweepSpecError(where, f"must be > 0, got lo = {lo:g}", "use a positive lower bound")
    return lo, hi


def _check_options(options: Mapping[str, Any], origin: str) -> dict:
    fields_ = _loop_option_fields()
    bad = set(options) - set(fields_)
    if bad:
        raise SweepSpecError(f"options.{sorted(bad)[0]}", f"unknown loop option in {origin}",
                             f"use only {', '.join(sorted(fields_))}")
    return dict(options)


def _apply_overrides(sc: Scenario, overrides: Mapping[str, Any], where: str) -> Scenario:
    if not overrides:
        return sc
    text = overrides.get("degrade")
    if text is not None:  # camera-model text on top of the scene's [degrade] table, as `run --degrade`;
        if not isinstance(text, str):  # applied first, so that degrade.KEY axes override its items
            raise SweepSpecError(f"{where}.degrade", f"expected camera-model text, got {text!r}",
                                 'write e.g. "mild" or "harsh,jpeg=50"')
        sc = sc.replace(degrade=sc.degrade.with_text(text))
    d = sc.to_dict()
    keys = _section_keys(sc)
    for key, v in overrides.items():
        if key == "degrade":
            continue
        sec, _, k = key.partition(".")
        if sec not in keys or k not in keys[sec]:
            raise SweepSpecError(f"{where}.{key}", "unknown scenario key",
                                 "write 'section.key' with a key of the scenario TOML, e.g. controller.k")
        if isinstance(d[sec], list):  # several [[obstacle]] tables: which one would the key mean?
            raise SweepSpecError(f"{where}.{key}", "the scene has several obstacles ([[obstacle]] tables)",
                                 "sweep over scenario files instead, one per obstacle layout")
        d[sec][k] = v
    return Scenario.from_dict(d, origin=where)


def build_spec(data: Mapping[str, Any], *, origin: str = "<dict>", base_dir: Path | None = None) -> SweepSpec:
    """Validate a parsed spec (the TOML's tables) into a :class:`SweepSpec`."""
    unknown = set(data) - {"sweep", "options", "scenario", "axes"}
    if unknown:
        raise SweepSpecError(sorted(unknown)[0], f"unknown table in {origin}", "use [sweep], [options], [scenario], [axes.*]")
    sw = dict(data.get("sweep", {}))
    allowed = {"name", "scenario", "seed", "t_final", "baseline", *FAST_KEYS}
    bad = set(sw) - allowed
    if bad:
        raise SweepSpecError(f"sweep.{sorted(bad)[0]}", f"unknown key in {origin}", f"use only {', '.join(sorted(allowed))}")
    scen_path = sw.get("scenario")
    if scen_path is not None:
        p = Path(scen_path)
        if base_dir is not None and not p.is_absolute():
            p = base_dir / p
        try:
            sc = load_scenario(p)
        except ScenarioError as exc:
            raise SweepSpecError("sweep.scenario", str(exc), "pass an existing, valid scenario TOML") from None
    else:
        sc = paper_scenario()
    seed = sw.get("seed", 0)
    if isinstance(seed, bool) or not isinstance(seed, int):
        raise SweepSpecError("sweep.seed", f"expected an integer, got {seed!r}", "write seed = 0")
    t_final = sw.get("t_final")
    if t_final is not None:
        try:
            config.check_positive("sweep.t_final", t_final)
        except ConfigError:
            raise SweepSpecError("sweep.t_final", f"must be > 0 s, got {t_final!r}", "write t_final = 60.0") from None
    baseline = sw.get("baseline")
    if baseline not in (None, "smooth"):
        raise SweepSpecError("sweep.baseline", f"unknown baseline {baseline!r}", 'use "smooth" or leave it out')
    overrides = dict(data.get("scenario", {}))
    sc = _apply_overrides(sc, overrides, "scenario")
    options = _check_options(data.get("options", {}), origin)
    if "background" in options and isinstance(options["background"], str) and base_dir is not None:
        options["background"] = _resolve_background(options["background"], base_dir)
    axes_tab = data.get("axes", {})
    if not isinstance(axes_tab, Mapping):
        raise SweepSpecError("axes", "expected tables [axes.NAME]", "write [axes.start] random = 100")
    axes = []
    for name, table in axes_tab.items():
        ax = _check_axis(name, table, sc)
        if name == "background" and ax.values is not None and base_dir is not None:
            ax = dataclasses.replace(ax, values=tuple(_resolve_background(v, base_dir) if isinstance(v, str) else v
                                                      for v in ax.values))
        axes.append(ax)
    fast = {k: sw[k] for k in FAST_KEYS if k in sw}
    for k in ("fast", "roi", "int8", "vector"):
        if k in fast and not isinstance(fast[k], bool):
            raise SweepSpecError(f"sweep.{k}", f"expected true or false, got {fast[k]!r}", f"write {k} = true")
    if "lockstep" in fast and (isinstance(fast["lockstep"], bool) or not isinstance(fast["lockstep"], int)
                               or fast["lockstep"] < 1):
        raise SweepSpecError("sweep.lockstep", f"expected an integer >= 1, got {fast['lockstep']!r}",
                             "write lockstep = 32 (runs advanced together per task)")
    if "roi_px" in fast and fast["roi_px"] not in (32, 64):
        raise SweepSpecError("sweep.roi_px", f"expected 32 or 64 (network-input px), got {fast['roi_px']!r}",
                             "write roi_px = 32 (the default) or 64")
    if fast and not fast.get("fast") and set(fast) - {"fast"}:
        raise SweepSpecError(f"sweep.{sorted(set(fast) - {'fast'})[0]}", "is an option of the fast loop",
                             "add fast = true to [sweep], or remove it")
    spec = SweepSpec(name=str(sw.get("name", "sweep")), scenario=sc, options=options, scenario_overrides=overrides,
                     axes=tuple(axes), seed=int(seed), t_final=None if t_final is None else float(t_final),
                     baseline=baseline, fast=fast, origin=origin)
    _check_values(spec)
    return spec


def _resolve_background(name: str, base_dir: Path) -> str:
    p = Path(name).expanduser()
    if (p.suffix or "/" in name) and not p.is_absolute():
        return str((base_dir / p).resolve())
    return name


def _check_values(spec: SweepSpec) -> None:
    """Build the options and scenario of each grid value once, so a bad value is named up front."""
    from ..closedloop.camera import LoopOptions

    fields_ = _loop_option_fields()
    try:
        LoopOptions(**spec.options)
    except (ScenarioError, TypeError, ValueError) as exc:
        raise SweepSpecError("options", str(exc), "fix the [options] table") from None
    for ax in spec.axes:
        if ax.name in ("start", "scene"):
            continue
        if ax.values is not None:
            items = [(f"axes.{ax.name}.values[{i}]", v) for i, v in enumerate(ax.values)]
        else:  # a random axis: the values its runs will draw (the same seed), each distinct one once
            kind = next(k for k in _RANDOM_KINDS if k in ax.draw)
            seen: dict[str, Any] = {}
            for v in _draw_values(ax, spec.seed):
                seen.setdefault(repr(v), v)
            items = [(f"axes.{ax.name}.{kind}", v) for v in seen.values()]
        for where, v in items:
            try:
                if ax.name == "baseline":
                    if v not in ("hybrid", "smooth"):
                        raise ValueError(f"unknown controller {v!r}; use \"hybrid\" or \"smooth\"")
                elif ax.name in fields_:
                    LoopOptions(**{**spec.options, ax.name: v})
                else:
                    _apply_overrides(spec.scenario, {ax.name: v}, "axes")
            except (ScenarioError, TypeError, ValueError) as exc:
                fix = (f"fix or remove this value of axes.{ax.name}" if ax.values is not None else
                       f"draw only valid values: change axes.{ax.name}.{where.rsplit('.', 1)[1]}")
                raise SweepSpecError(where, f"{v!r} is not valid ({exc})", fix) from None
    for ax in spec.axes:
        if ax.name == "start" and ax.values is not None and not any(a.name == "scene" for a in spec.axes):
            for i, v in enumerate(ax.values):
                try:
                    spec.scenario.validate_start(v, f"axes.start.values[{i}]")
                except ScenarioError as exc:
                    raise SweepSpecError(exc.field_name, exc.problem, exc.fix) from None


def load_spec(path: str | Path) -> SweepSpec:
    """Read and validate a sweep spec TOML."""
    path = Path(path)
    data = read_toml_file(path, field="SPEC", what="sweep spec", error=SweepSpecError)
    return build_spec(data, origin=str(path), base_dir=path.parent)


def spec_from_flags(*, scenario: str | Path | None = None, starts: int | None = None, detector: str | None = None,
                    background: str | None = None, occlusion: bool | None = None, seed: int = 0,
                    t_final: float | None = None, camera_rate_hz: float | None = None, name: str = "sweep",
                    fast: bool = False) -> SweepSpec:
    """The spec of ``sourceseek sweep --scenario ... --starts N ...`` (the common axes as flags)."""
    data: dict[str, Any] = {"sweep": {"name": name, "seed": int(seed)}, "options": {}, "axes": {}}
    if scenario is not None:
        data["sweep"]["scenario"] = str(Path(scenario).resolve())
    if t_final is not None:
        data["sweep"]["t_final"] = float(t_final)
    if fast:
        data["sweep"]["fast"] = True
    for k, v in (("detector", detector), ("background", background), ("occlusion", occlusion),
                 ("camera_rate_hz", camera_rate_hz)):
        if v is not None:
            data["options"][k] = v
    if starts is not None:
        data["axes"]["start"] = {"random": int(starts)}
    return build_spec(data, origin="<flags>", base_dir=Path.cwd())


# --------------------------------------------------------------------------- planning


def _draw_values(ax: Axis, seed: int) -> list:
    if ax.values is not None:
        return list(ax.values)
    rng = _axis_rng(seed, ax.name)
    n = int(ax.random)
    kind = next(k for k in _RANDOM_KINDS if k in ax.draw)
    spec = ax.draw[kind]
    if kind == "choice":
        return [spec[i] for i in rng.integers(0, len(spec), size=n)]
    lo, hi = float(spec[0]), float(spec[1])
    if kind == "uniform":
        return [float(v) for v in rng.uniform(lo, hi, size=n)]
    if kind == "log_uniform":
        return [float(v) for v in np.exp(rng.uniform(math.log(lo), math.log(hi), size=n))]
    return [int(v) for v in rng.integers(int(lo), int(hi), size=n, endpoint=True)]


def _scene_bounds(ax: Axis, sc: Scenario) -> dict[str, tuple[float, float]]:
    base = {"obstacle_x_px": sc.obstacle.center[0], "obstacle_y_px": sc.obstacle.center[1],
            "obstacle_radius_px": sc.obstacle.radius, "source_x_px": sc.source.center[0],
            "source_y_px": sc.source.center[1], "source_radius_px": sc.source.radius}
    out = {}
    for k in SCENE_KEYS:
        v = ax.draw.get(k, base[k])
        out[k] = (float(v), float(v)) if isinstance(v, (int, float)) else (float(v[0]), float(v[1]))
    return out


def draw_scenes(ax: Axis, sc: Scenario, seed: int, fixed_starts: Sequence | None = None) -> list[tuple[Scenario, int]]:
    """``ax.random`` valid scenes (with the redraws each needed). A draw is valid when the scenario
    accepts it and every fixed start (or the scenario's own start) is valid in it."""
    bounds = _scene_bounds(ax, sc)
    max_redraws = int(ax.draw.get("max_redraws", 1000))
    rng = _axis_rng(seed, "scene")
    starts = list(fixed_starts) if fixed_starts else [sc.robot.start]
    out: list[tuple[Scenario, int]] = []
    reasons: dict[str, int] = {}
    for i in range(int(ax.random)):
        for redraw in range(max_redraws + 1):
            v = {k: float(rng.uniform(lo, hi)) for k, (lo, hi) in bounds.items()}
            d = sc.to_dict()
            obs = d["obstacle"][0] if isinstance(d["obstacle"], list) else d["obstacle"]  # several: the first one
            obs.update(center=[v["obstacle_x_px"], v["obstacle_y_px"]], radius=v["obstacle_radius_px"])
            d["source"].update(center=[v["source_x_px"], v["source_y_px"]], radius=v["source_radius_px"])
            try:
                cand = Scenario.from_dict(d, origin=f"axes.scene draw {i}")
                for j, st in enumerate(starts):
                    cand.validate_start(st, "start" if fixed_starts else "robot.start")
            except ScenarioError as exc:
                reasons[exc.field_name] = reasons.get(exc.field_name, 0) + 1
                continue
            out.append((cand, redraw))
            break
        else:
            worst = max(reasons, key=reasons.get) if reasons else "?"
            raise SweepSpecError(
                "axes.scene", f"no valid scene in {max_redraws + 1} draws for scene {i} (rejections by field: "
                f"{dict(sorted(reasons.items(), key=lambda kv: -kv[1]))}; most often {worst})",
                "widen or move the ranges (e.g. keep the source's disc clear of the obstacle's covering diamond, "
                "radius*sqrt(2) + margin), or raise axes.scene.max_redraws")
    return out


def _free_starts(sc: Scenario, n: int, seed: int, ax: Axis) -> list[tuple[float, float]]:
    from ..world.sampling import random_starts

    try:
        pts = random_starts(sc, n, seed=seed, min_gap_px=float(ax.draw.get("min_gap_px", 5.0)),
                            border_px=float(ax.draw.get("border_px", 2.0)))
    except ConfigError as exc:  # an option random_starts refuses, named as the spec's key
        raise SweepSpecError(f"axes.start.{exc.field}", exc.problem, exc.fix) from None
    except ValueError as exc:
        raise SweepSpecError("axes.start", str(exc), "lower axes.start.min_gap_px / border_px") from None
    return [(float(x), float(y)) for x, y in pts]


_FINGERPRINTS: dict[tuple, str] = {}

_MODEL_FILES = {"yolo": ("yolo",), "rtdetr": ("rtdetr",), "hybrid": ("yolo", "rtdetr", "eca"),
                "cascade": ("yolo", "rtdetr"), "fused": ("yolo", "rtdetr"), "oracle": ("yolo", "rtdetr")}
"""The model files each position source loads (as ``load_estimator`` builds it); a source not listed loads none."""


def content_sha256(p: Path) -> str:
    """The SHA-256 (hex) of a file's content (``perception.thresholds.model_sha256``, the one file hash: the value
    ``score_thresholds.json`` and the evaluation cache's ``model_file_id`` hold), hashed again only when its size or
    modification time changes (``OSError`` where it cannot be read)."""
    from ..perception.thresholds import model_sha256

    st = p.stat()
    key = (str(p), st.st_size, st.st_mtime_ns)
    if key not in _FINGERPRINTS:
        _FINGERPRINTS[key] = model_sha256(p)
    return _FINGERPRINTS[key]


def models_fingerprint(detector: str, models_dir: str | None, eca: str | None = None) -> str | None:
    """sha256 (16 hex) of the model files a detector uses (``eca``: the hybrid's ECA option, a variant's name or a
    file), so that retrained models give new run ids (a resumed sweep never mixes rows of two model versions); None
    for sources without models."""
    from ..perception.estimators import _eca_path, detector_model_path

    kinds = _MODEL_FILES.get(detector)
    if not kinds:
        return None
    paths = [(_eca_path(models_dir, eca) if k == "eca" else detector_model_path(k, models_dir)) for k in kinds]
    h = hashlib.sha256()
    for p in paths:
        try:
            h.update(content_sha256(Path(p)).encode())
        except OSError:
            h.update(f"missing:{p}".encode())
    return h.hexdigest()[:16]


def estimator_fingerprint(detector: str, models_dir: str | None, eca: str | None = None) -> str | None:
    """What a process's cache of loaded estimators is keyed on beside their options (the fast sweep's, the
    camera-rate study's workers'): :func:`models_fingerprint` and the content of the ``score_thresholds.json`` the
    detectors read their calibrated score threshold from, so that a model retrained or calibrated again in the same
    Python session is loaded again instead of served from the cache. None for sources without models."""
    from ..perception.estimators import detector_model_path
    from ..perception.thresholds import THRESHOLDS_FILE

    fp = models_fingerprint(detector, models_dir, eca)
    if fp is None:
        return None
    tables = dict.fromkeys(detector_model_path(k, models_dir).parent / THRESHOLDS_FILE
                           for k in _MODEL_FILES[detector] if k != "eca")
    for p in tables:
        try:
            fp += ":" + content_sha256(p)[:16]
        except OSError:
            fp += ":none"
    return fp


def check_models_unchanged(run: RunSpec) -> str | None:
    """None if the model files of ``run`` are those it was planned with, else the error message: a model file
    replaced while a sweep runs (a retrained model copied into the package or the models folder) would otherwise
    mix two model versions under run ids that name one."""
    if run.models is None:
        return None
    now = models_fingerprint(str(run.options.get("detector")), run.options.get("models_dir"),
                             run.options.get("eca"))
    if now == run.models:
        return None
    return (f"the model files of detector {run.options.get('detector')!r} changed after the sweep was planned "
            f"(fingerprint {run.models}, now {now}); this run was not computed. Fix: run the same sweep command "
            f"again: it plans with the current files (new run ids) and computes those runs; rows of the old files "
            f"keep their own ids")


_UNSET_NOT_IN_ID = ("second_opinion", "gate_reset", "gate_reset_tol_px", "gate_reset_scale_bound",
                    "gate_reset_heading_bound_deg", "gate_score", "gate_score_motion", "eca")
"""Loop options added in sessions 8 and 9: a run that leaves them unset (None: the preset's value), with a loop they
leave as it was (:func:`~sourceseek.loopconfig.drop_inactive_additions`), keeps the run id it had before they
existed, so a sweep planned earlier resumes with its rows."""


def run_id_of(payload: Mapping[str, Any]) -> str:
    return hashlib.sha256(json.dumps(payload, sort_keys=True, default=str).encode()).hexdigest()[:16]


def plan_runs(spec: SweepSpec) -> list[RunSpec]:
    """Every run of ``spec``, in a deterministic order (same spec and seed -> same runs and ids)."""
    from ..closedloop.camera import LoopOptions

    option_fields = _loop_option_fields()
    # the fast loop's ROI crop size is pinned in the run ids (its default changed from 64 to 32 px): a resumed
    # sweep never mixes rows perceived with two crop sizes
    fast_payload = dict(spec.fast)
    if fast_payload.get("fast") and fast_payload.get("roi", True):
        fast_payload.setdefault("roi_px", ROI_DEFAULT_PX)
    by_name = {a.name: a for a in spec.axes}
    start_ax, scene_ax = by_name.get("start"), by_name.get("scene")
    if scene_ax is not None:
        fixed = list(start_ax.values) if (start_ax is not None and start_ax.values is not None) else None
        scenes = draw_scenes(scene_ax, spec.scenario, spec.seed, fixed)
    else:
        scenes = [(spec.scenario, 0)]
    other = [a for a in spec.axes if a.name not in ("start", "scene")]
    other_values = [_draw_values(a, spec.seed) for a in other]
    runs: list[RunSpec] = []
    index = 0
    for s_i, (sc, redraws) in enumerate(scenes):
        if start_ax is None:
            starts = [None]
        elif start_ax.values is not None:
            starts = list(start_ax.values)
        else:
            starts = _free_starts(sc, int(start_ax.random), _stable_seed(spec.seed, "start", s_i), start_ax)
        for st_i, st in enumerate(starts):
            for combo in itertools.product(*other_values) if other else [()]:
                axes_vals: dict[str, Any] = {}
                if scene_ax is not None:
                    axes_vals["scene"] = s_i
                if start_ax is not None:
                    axes_vals["start"] = [st[0], st[1]]
                opts = dict(spec.options)
                overrides: dict[str, Any] = {}
                baseline = spec.baseline
                for a, v in zip(other, combo):
                    axes_vals[a.name] = v
                    if a.name == "baseline":
                        baseline = None if v == "hybrid" else v
                    elif a.name in option_fields:
                        opts[a.name] = v
                    else:
                        overrides[a.name] = v
                run_sc = _apply_overrides(sc, overrides, "axes")
                if st is not None:
                    run_sc = run_sc.with_start(st)
                    run_sc.validate_start(st, "axes.start")
                run_opts = LoopOptions.from_scenario(run_sc, **opts)
                # what the run executes with (explicit: the robust preset's in-gate score is on, so "off" is written)
                resolved = dataclasses.asdict(run_opts)
                if run_opts.eca_choice is not None:  # the hybrid's ECA as run (the loop's default is the tracked
                    resolved["eca"] = run_opts.eca_choice  # variant where it uses the in-gate score): in the id too
                gate_off = run_opts.loop_config.gate_score is None
                if gate_off:
                    resolved["gate_score"] = "off"
                sc_run = run_sc.to_dict()
                # ... and what names it: settings added later leave the id where they leave the loop as it was
                # before them (older ids stay): unset options, the loop's inactive additions, the in-gate score off
                id_opts = copy.deepcopy(resolved)
                for k in _UNSET_NOT_IN_ID:
                    if id_opts.get(k) is None:
                        id_opts.pop(k, None)
                if gate_off:
                    id_opts.pop("gate_score", None)
                sc_id = copy.deepcopy(sc_run)
                for loop_d in (id_opts.get("loop"), sc_id.get("loop")):
                    if isinstance(loop_d, dict):
                        drop_inactive_additions(loop_d)
                        if gate_off:  # also where an option turned the scenario's (default) score off
                            loop_d.pop("gate_score", None)
                            loop_d.pop("gate_score_motion", None)
                payload = {"scenario": sc_id, "baseline": baseline, "t_final": spec.t_final,
                           "fast": fast_payload}
                if "seed" not in opts:
                    resolved["seed"] = id_opts["seed"] = _stable_seed(
                        spec.seed, payload, {k: v for k, v in id_opts.items() if k != "seed"})
                payload["options"] = id_opts
                # what the names do not pin down: the model files, and the camera model a preset name expands to
                models = models_fingerprint(str(resolved.get("detector")), resolved.get("models_dir"),
                                            resolved.get("eca"))
                if models is not None:
                    payload["models"] = models
                sched = run_sc.degrade.camera_schedule
                if sched is not None:  # the models its segments' texts expand to (plain runs: ids unchanged)
                    if fast_payload.get("fast"):
                        _refuse_fast_schedule(sched, overrides, spec)
                    payload["degrade_schedule"] = sched.to_text()
                elif not run_sc.degrade.model.is_identity:
                    payload["degrade_model"] = run_sc.degrade.model.to_text()
                runs.append(RunSpec(run_id=run_id_of(payload), index=index, scenario=sc_run,
                                    options=resolved, axes=axes_vals, baseline=baseline, t_final=spec.t_final,
                                    fast=dict(spec.fast), scene_redraws=int(redraws), models=models))
                index += 1
    return runs


def _refuse_fast_schedule(sched, overrides: Mapping[str, Any], spec: SweepSpec) -> None:
    """The fast loop (sweep_fast / sweep_lockstep) renders one camera model per run: a run whose camera follows
    a schedule is refused there, naming where the schedule came from and the standard loop as the way to run it."""
    from ..world.camera_schedule import is_schedule_text

    if is_schedule_text(overrides.get("degrade")):
        origin = f"axes.degrade value {overrides['degrade']!r}"
    elif "degrade.schedule" in overrides:
        origin = f"axes.\"degrade.schedule\" value {overrides['degrade.schedule']!r}"
    else:
        origin = f"the scenario ({spec.origin}: [scenario] overrides or the scenario file's [degrade] schedule)"
    raise SweepSpecError("sweep.fast", f"the camera of these runs follows a camera-condition schedule "
                         f"({sched.to_text()!r}, from {origin}), and the fast loop renders one camera model per run",
                         "remove fast = true (and its options) from [sweep]: the standard loop runs schedules; or "
                         "sweep camera models one per run (e.g. [axes.degrade] values = [\"clean\", \"harsh\"])")
