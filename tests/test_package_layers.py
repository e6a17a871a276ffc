"""The package's layers: a module imports only from its own layer or the layers below it, so the core
(moments, the world, SLAM, attacks, agents) never depends on the studies built on it. Every
``trustnav_core`` import counts, also the ones inside functions (parsed, nothing is imported)."""

import ast
import pathlib

import pytest

PACKAGE = pathlib.Path(__file__).resolve().parents[1] / "trustnav_core"
# lowest first; a name is a subpackage or a top-level module of trustnav_core
LAYERS = (
    {"reproducible", "registry", "records", "manifest", "cli_types", "_malloc", "_install"},  # infrastructure
    {"moments", "slam", "runtime", "attacks", "viz"},  # the mathematics, the filter, plotting
    {"world"},  # the robot's world (uses the EKF-SLAM)
    {"agents"},
    {"experiments", "checks"},
    {"bench"},
    {"cli", "_registration", "__init__"},  # entry points
)
LAYER_OF = {name: i for i, names in enumerate(LAYERS) for name in names}


def _unit(path: pathlib.Path) -> str:
    rel = path.relative_to(PACKAGE)
    return rel.parts[0] if len(rel.parts) > 1 else rel.stem


def _imports(path: pathlib.Path):
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.ImportFrom) and node.module and node.module.split(".")[0] == "trustnav_core":
            parts = node.module.split(".")
            yield from ([parts[1]] if len(parts) > 1 else [a.name for a in node.names])
        elif isinstance(node, ast.Import):
            yield from (a.name.split(".")[1] for a in node.names if a.name.startswith("trustnav_core."))


MODULES = sorted(PACKAGE.rglob("*.py"))


def test_every_part_of_the_package_has_a_layer():
    assert {_unit(p) for p in MODULES} <= set(LAYER_OF), {_unit(p) for p in MODULES} - set(LAYER_OF)


@pytest.mark.parametrize("path", MODULES, ids=lambda p: str(p.relative_to(PACKAGE)))
def test_a_module_imports_nothing_from_a_higher_layer(path):
    mine = LAYER_OF[_unit(path)]
    above = sorted({t for t in _imports(path) if t in LAYER_OF and LAYER_OF[t] > mine})
    assert not above, f"{path.relative_to(PACKAGE)} (layer {mine}) imports {above} from a higher layer"
