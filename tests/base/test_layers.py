"""The package layering, read from every import statement in the source (module level, inside
functions and under TYPE_CHECKING alike): each layer imports only the layers below it."""

from __future__ import annotations

import ast
import importlib
import importlib.util
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]

#: Rank of each layer; a module may import a module of the same or a lower rank. `drivers` and
#: `perception` sit beside geometry: they may use the base, the model and geometry only.
BASE = ("mobile_arm.config", "mobile_arm.errors", "mobile_arm.exit_codes",
        "mobile_arm.jsonout", "mobile_arm.signals", "mobile_arm.stats", "mobile_arm.text")
LAYERS = {
    "mobile_arm.model": 1,
    "mobile_arm.geometry": 2,
    "mobile_arm.safety": 3,
    "mobile_arm.planning": 4,
    "mobile_arm.recording": 5,
    "mobile_arm.runtime": 6,
    "mobile_arm.sim": 7,
    "mobile_arm.cli": 8,
}
DEVICES = ("drivers", "perception")
DEVICE_RANK = 2


def layer(module: str) -> tuple[str, int]:
    """(layer name, rank) of a dotted module name of the project."""
    if module in BASE:
        return "base", 0
    for name, rank in LAYERS.items():
        if module == name or module.startswith(name + "."):
            return name, rank
    top = module.split(".")[0]
    if top in DEVICES:
        return top, DEVICE_RANK
    raise AssertionError(f"{module} belongs to no layer")


def project_modules() -> dict[str, Path]:
    out = {}
    for top in ("mobile_arm", *DEVICES):
        for path in sorted((ROOT / top).rglob("*.py")):
            parts = path.relative_to(ROOT).with_suffix("").parts
            name = ".".join(parts[:-1] if parts[-1] == "__init__" else parts)
            out[name] = path
    return out


def imports(path: Path, module: str) -> list[tuple[int, str]]:
    """(line, imported module) of every import of a project module in the file."""
    is_package = path.name == "__init__.py"
    tree = ast.parse(path.read_text(), str(path))
    found = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            found += [(node.lineno, a.name) for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = module.split(".")
                base = base[: len(base) - node.level + (1 if is_package else 0)]
                name = ".".join([*base, node.module] if node.module else base)
            else:
                name = node.module or ""
            found.append((node.lineno, name))
            # `from pkg import sub`: the submodule is what is imported
            found += [(node.lineno, f"{name}.{a.name}") for a in node.names
                      if importlib.util.find_spec(name) is not None
                      and _is_submodule(name, a.name)]
    return [(line, name) for line, name in found
            if name.split(".")[0] in ("mobile_arm", *DEVICES)]


def _is_submodule(package: str, name: str) -> bool:
    spec = importlib.util.find_spec(package)
    if spec is None or not spec.submodule_search_locations:
        return False
    return any((Path(p) / f"{name}.py").exists() or (Path(p) / name).is_dir()
               for p in spec.submodule_search_locations)


MODULES = project_modules()


@pytest.mark.parametrize("module", sorted(m for m in MODULES if m != "mobile_arm"))
def test_imports_point_down(module: str) -> None:
    own, rank = layer(module)
    bad = []
    for line, name in imports(MODULES[module], module):
        if name == "mobile_arm":
            bad.append((line, name, "the facade (import the defining module)"))
            continue
        other, other_rank = layer(name)
        if other == own:
            continue
        if own in DEVICES and other in DEVICES:
            bad.append((line, name, f"{own} and {other} are independent"))
        elif other_rank > rank or (other in DEVICES and rank <= DEVICE_RANK):
            bad.append((line, name, f"{own} (rank {rank}) is below {other} (rank {other_rank})"))
    assert not bad, "\n".join(f"{MODULES[module].relative_to(ROOT)}:{ln}: imports {n}: {why}"
                              for ln, n, why in bad)


def test_every_module_has_a_layer() -> None:
    for module in MODULES:
        if module != "mobile_arm":
            layer(module)


def test_the_check_catches_an_upward_import(tmp_path: Path) -> None:
    """The checker itself: an upward import in a model module is found."""
    path = tmp_path / "robot.py"
    path.write_text("def f():\n    from mobile_arm.planning.regions import iris\n")
    found = imports(path, "mobile_arm.model.robot")
    assert found == [(2, "mobile_arm.planning.regions")]
    assert layer("mobile_arm.planning.regions")[1] > layer("mobile_arm.model.robot")[1]


def test_moved_modules_import_as_their_new_home() -> None:
    """The flat names of earlier releases are the same module objects as their new homes."""
    import mobile_arm

    for old, new in mobile_arm.MOVED.items():
        assert importlib.import_module(old) is importlib.import_module(new), old
    from mobile_arm.cbf import SafetyFilter

    from mobile_arm.safety.cbf import SafetyFilter as Home

    assert SafetyFilter is Home
    assert importlib.import_module("mobile_arm.safety.cbf").__spec__.name == "mobile_arm.safety.cbf"


def test_the_suite_caches_in_its_own_folder() -> None:
    """The suite never writes workspace or goal-region caches into the user's cache."""
    import os
    from pathlib import Path

    from mobile_arm.planning.workspace import CACHE_ENV, cache_dir

    assert CACHE_ENV in os.environ and "mobile-arm-test-cache-" in os.environ[CACHE_ENV]
    assert cache_dir() == Path(os.environ[CACHE_ENV])
