"""The import graph of the package (docs/architecture.md): imports flow one way, there is no circle,
and the runtime perception imports nothing from world.

Every ``import`` counts, also those inside functions (a lazy import is still a dependency); only
imports under ``if TYPE_CHECKING:`` (annotations) are left out. The graph is read from the source
with ``ast``: nothing is imported.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

import sourceseek

ROOT = Path(sourceseek.__file__).resolve().parent

LAYERS = {
    "errors": 0,
    "config": 1, "units": 1, "io": 1, "limits": 1, "interrupts": 1, "hybrid": 1,
    "loopconfig": 1.5,  # the loop's settings (issue 9): on config, under control and world
    "control": 2, "world": 2,
    "perception": 3,
    "closedloop": 4,
    "envs": 5, "experiments": 5,
    "cli": 6,
}
"""A package may import its own modules and packages of a lower layer only. ``hybrid`` imports nothing
of ours at all (a generic HDS solver); the flat API ``sourceseek/__init__.py`` imports by name, lazily."""

OFFLINE_PERCEPTION = {"training", "train_options", "eca_training", "evaluate", "regimes", "calibration"}
"""Offline perception (training, labelling, evaluation): may import world. Everything else in
perception is runtime and may not, directly or through another module."""

RUNTIME_PERCEPTION = {"perception", "detections", "detectors", "eca", "estimators", "subpixel", "thresholds"}
"""The runtime perception (image in, position out; onnxruntime only). Listed, not derived, so that a new
perception module has to be placed on one side or the other (test below)."""

KNOWN_CYCLES: list[set[str]] = []
"""Circles still there, each with the reason (through imports inside functions). None: the last one,
perception.eca <-> perception.hybrid, went away when eca.py was split into the runtime ECA (eca) and its
labelling and training (eca_training), and hybrid.py became estimators.py (issue 8)."""


def _modules() -> dict[str, Path]:
    out = {}
    for p in ROOT.rglob("*.py"):
        parts = list(p.relative_to(ROOT.parent).with_suffix("").parts)
        if parts[-1] == "__init__":
            parts = parts[:-1]
        out[".".join(parts)] = p
    return out


MODULES = _modules()


def _imports(name: str, path: Path) -> set[str]:
    is_pkg = path.name == "__init__.py"
    found: set[str] = set()

    def resolve(level: int, module: str | None) -> str:
        if level == 0:
            return module or ""
        base = name.split(".") if is_pkg else name.split(".")[:-1]
        base = base[: len(base) - (level - 1)]
        return ".".join(base + ([module] if module else []))

    class Visitor(ast.NodeVisitor):
        def visit_If(self, node: ast.If) -> None:
            t = node.test
            if getattr(t, "id", None) == "TYPE_CHECKING" or getattr(t, "attr", None) == "TYPE_CHECKING":
                for n in node.orelse:
                    self.visit(n)
                return
            self.generic_visit(node)

        def visit_Import(self, node: ast.Import) -> None:
            found.update(a.name for a in node.names)

        def visit_ImportFrom(self, node: ast.ImportFrom) -> None:
            target = resolve(node.level, node.module)
            for a in node.names:
                sub = f"{target}.{a.name}"
                found.add(sub if sub in MODULES else target)

    Visitor().visit(ast.parse(path.read_text(encoding="utf-8")))
    out = set()
    for f in found:
        while f and f not in MODULES and "." in f:  # "sourceseek.control.measurement.X" -> its module
            f = f.rsplit(".", 1)[0]
        if f in MODULES and f != name:
            out.add(f)
    return out


GRAPH = {m: _imports(m, p) for m, p in MODULES.items()}


def _package(module: str) -> str:
    parts = module.split(".")
    return parts[1] if len(parts) > 1 else ""


def _cycles() -> list[set[str]]:
    """Strongly connected components with more than one module (Tarjan)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on: set[str] = set()
    comps: list[set[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on.add(v)
        for w in GRAPH[v]:
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = set()
            while True:
                w = stack.pop()
                on.discard(w)
                comp.add(w)
                if w == v:
                    break
            if len(comp) > 1:
                comps.append(comp)

    for v in sorted(GRAPH):
        if v not in index:
            visit(v)
    return comps


def test_the_graph_is_read():
    # the reader must see real edges, or every check below would pass vacuously
    assert "sourceseek.hybrid.solver" in GRAPH["sourceseek.closedloop.simulate"] or \
        "sourceseek.hybrid" in GRAPH["sourceseek.closedloop.simulate"]
    assert "sourceseek.errors" in GRAPH["sourceseek.config"]
    assert "sourceseek.perception.estimators" in GRAPH["sourceseek.perception.eca_training"]  # a lazy import counts
    assert "sourceseek.world.sampling" in GRAPH["sourceseek.perception.eca_training"]  # so does a world one


def test_no_import_circle_except_the_known_ones():
    found = _cycles()
    new = [sorted(c) for c in found if c not in KNOWN_CYCLES]
    assert not new, f"import circles: {new}; break them (move the shared part down a layer, or import for " \
                    "annotations only under `if TYPE_CHECKING:`)"
    gone = [sorted(c) for c in KNOWN_CYCLES if c not in found]
    assert not gone, f"{gone} is no longer a circle: remove it from KNOWN_CYCLES"


def test_imports_flow_down_the_layers():
    bad = []
    for m, deps in GRAPH.items():
        pm = _package(m)
        if pm == "":  # the flat API facade
            continue
        if pm not in LAYERS:
            pytest.fail(f"new package sourceseek.{pm}: give it a layer in LAYERS here and in docs/architecture.md")
        for d in deps:
            pd_ = _package(d)
            if pd_ == pm:
                continue
            if pm == "hybrid" or pd_ == "" or LAYERS.get(pd_, 99) >= LAYERS[pm]:
                bad.append(f"{m} -> {d}")
    assert not bad, "imports against the layers (docs/architecture.md): " + ", ".join(sorted(bad))


def _reachable(module: str) -> set[str]:
    seen, todo = set(), [module]
    while todo:
        for d in GRAPH[todo.pop()]:
            if d not in seen:
                seen.add(d)
                todo.append(d)
    return seen


def test_every_perception_module_is_runtime_or_offline():
    names = {m.rsplit(".", 1)[-1] if m != "sourceseek.perception" else "perception"
             for m in GRAPH if _package(m) == "perception"}
    assert names == RUNTIME_PERCEPTION | OFFLINE_PERCEPTION, \
        f"perception modules {sorted(names ^ (RUNTIME_PERCEPTION | OFFLINE_PERCEPTION))}: put each in " \
        "RUNTIME_PERCEPTION or OFFLINE_PERCEPTION here (and in docs/architecture.md)"
    assert not RUNTIME_PERCEPTION & OFFLINE_PERCEPTION


def test_runtime_perception_imports_nothing_from_world():
    runtime = sorted(m for m in GRAPH if _package(m) == "perception"
                     and (m.rsplit(".", 1)[-1] in RUNTIME_PERCEPTION or m == "sourceseek.perception"))
    assert {"sourceseek.perception.detectors", "sourceseek.perception.detections", "sourceseek.perception.eca",
            "sourceseek.perception.estimators"} <= set(runtime)
    # directly or through any chain of imports (lazy ones included): no world, no control, no offline perception
    bad = {m: sorted(d for d in _reachable(m) if _package(d) in ("world", "control")
                     or (_package(d) == "perception" and d.rsplit(".", 1)[-1] in OFFLINE_PERCEPTION))
           for m in runtime}
    bad = {m: v for m, v in bad.items() if v}
    assert not bad, f"runtime perception imports world, control or offline perception: {bad}"


def test_runtime_perception_runs_without_world():
    """Importing the runtime perception and building the hybrid estimator (the shipped models) loads no
    module of world (nor torch): checked in a fresh interpreter, so lazy imports that really run count."""
    import subprocess
    import sys

    code = ("import sys, sourceseek.perception.estimators as e, sourceseek.perception.eca as eca\n"
            "from sourceseek.perception.detectors import default_model_path\n"
            "if all(p.is_file() for p in (default_model_path('yolo'), default_model_path('rtdetr'), "
            "eca.default_eca_path())):\n"
            "    import numpy as np\n"
            "    est = e.load_estimator('hybrid')\n"
            "    est.estimate(np.zeros(est.input_shape, np.uint8))\n"
            "print(sorted(m for m in sys.modules if m.startswith(('sourceseek.world', 'sourceseek.control', 'torch'))"
            " or m in ('sourceseek.perception.eca_training', 'sourceseek.perception.training')))\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True,
                         env={**__import__("os").environ, "PYTHONPATH": str(ROOT.parent)})
    assert out.stdout.strip() == "[]", out.stdout + out.stderr
