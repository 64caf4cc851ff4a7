"""The package's layers (README, "Layout"; the docstring of cpmlang/__init__.py): no module
imports a package of a higher layer, at module level or inside a function.

Lower layers first; packages in one layer may import each other. A back-edge that cannot be
removed yet goes in ALLOWED with the reason, to be fixed by whoever owns the importing file.
"""

from __future__ import annotations

import ast
from pathlib import Path

PACKAGE = Path(__file__).resolve().parents[1] / "cpmlang"

LAYERS: list[set[str]] = [
    {"errors", "paths", "files", "numerics", "parallel", "provenance", "artifacts", "training"},  # plumbing shared by every layer
    {"geometry"},  # SE(3), frames, points: the one implementation
    {"objects"},  # procedural part-labelled objects (the part catalogue)
    {"lang", "registry"},  # the .cpm language and the primitive registry check each other
    {"scene", "trajectory"},  # the scene and trajectory files
    {"sim"},  # PyBullet worlds, rendering, trials
    {"tasks"},  # each task's categories, expert and score (light: imports sim where it runs a trial)
    {"robot"},  # a simulated arm that grasps F and executes a trajectory, scored by its task
    {"data"},  # demonstrations and training examples
    {"models"},  # primitive diffusion models (read data's example files)
    {"compose"},  # the composed sampler and the run pipeline
    {"baselines", "perception"},  # the comparison methods; the part segmenter
    {"api", "bench"},  # the Python API; the benchmark harness
    {"cli"},  # the cpmlang command
    {"__main__"},
]

# (importing module, imported package) -> why the back-edge is still there.
ALLOWED: dict[tuple[str, str], str] = {}

LAYER_OF = {name: i for i, layer in enumerate(LAYERS) for name in layer}


def _unit(module: str) -> str | None:
    """The layer unit (top-level package or module under cpmlang) of a dotted module name."""
    parts = module.split(".")
    if parts[0] != "cpmlang" or len(parts) < 2:
        return None
    return parts[1]


def _imports(path: Path) -> list[tuple[str, int]]:
    """Every ``cpmlang.X`` imported by a file (module-level and in functions), with its line."""
    found = []
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            found += [(alias.name, node.lineno) for alias in node.names]
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            if node.module == "cpmlang":  # `from cpmlang import lang`: a submodule, or the root's attributes
                found += [(f"cpmlang.{alias.name}", node.lineno) for alias in node.names if alias.name in LAYER_OF]
            else:
                found.append((node.module, node.lineno))
        elif isinstance(node, ast.ImportFrom) and node.level > 0:
            raise AssertionError(f"{path}:{node.lineno}: relative import (the test cannot place it)")
    return found


def _modules():
    for path in sorted(PACKAGE.rglob("*.py")):
        parts = path.relative_to(PACKAGE.parent).with_suffix("").parts
        name = ".".join(parts[:-1] if parts[-1] == "__init__" else parts)
        if name != "cpmlang":  # the root only re-exports, lazily (importlib)
            yield name, path


def _edges():
    for name, path in _modules():
        source = _unit(name)
        for imported, line in _imports(path):
            target = _unit(imported)
            if target is not None and target != source:
                yield name, source, target, f"{path.relative_to(PACKAGE.parent)}:{line}"


def test_every_package_has_a_layer():
    units = {_unit(name) for name, _ in _modules()}
    assert units - set(LAYER_OF) == set(), "add the new package or module to LAYERS"


def test_no_package_imports_a_higher_layer():
    back = [
        f"{where}: {name} imports cpmlang.{target} ({source} is layer {LAYER_OF[source]}, {target} is {LAYER_OF[target]})"
        for name, source, target, where in _edges()
        if LAYER_OF[target] > LAYER_OF[source] and (name, target) not in ALLOWED
    ]
    assert back == []


def test_every_allowed_back_edge_still_exists():
    seen = {(name, target) for name, _, target, _ in _edges()}
    assert set(ALLOWED) - seen == set(), "remove fixed entries from ALLOWED"


def test_the_walker_sees_function_level_imports(tmp_path):
    sample = tmp_path / "m.py"
    sample.write_text("def f():\n    from cpmlang.cli import main\n    import cpmlang.bench.report\n")
    assert [m for m, _ in _imports(sample)] == ["cpmlang.cli", "cpmlang.bench.report"]


def test_long_modules_say_why():
    """A module over ~300 lines states at its top why it is one module (a "Length" note)."""
    import ast

    silent = []
    for _name, path in _modules():
        text = path.read_text()
        if len(text.splitlines()) > 320:
            doc = ast.get_docstring(ast.parse(text)) or ""
            if "Length (" not in doc:
                silent.append(f"{path.relative_to(PACKAGE.parent)} ({len(text.splitlines())} lines)")
    assert silent == [], "split these modules or say why at their top: " + ", ".join(silent)
