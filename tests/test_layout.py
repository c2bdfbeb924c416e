"""The layout is the architecture: layers import downwards only, and the wheel lists every package.

Layers of ``turncal.service`` (docs/design.md section 4), each allowed to import the
ones named for it; ``turncal.drivers`` imports nothing of ``turncal.service``, and
``turncal.client`` (what a line program installs) nothing of turncal but itself.
"""

from __future__ import annotations

import ast
import tomllib
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
ALLOWED = {
    "calibration": set(),
    "plans": {"calibration"},
    "store": {"calibration"},
    "station": {"calibration", "plans", "store"},
    "reports": {"calibration", "plans", "store"},
    "sim": {"calibration", "plans", "store", "station", "reports"},
    "api": {"calibration", "plans", "store", "station", "reports"},
    "cli": {"calibration", "plans", "store", "station", "reports", "sim", "api", "serve"},
    "serve": {"calibration", "plans", "store", "station", "reports", "sim", "api", "log_lines"},
    "log_lines": set(),
}


def modules(folder: str) -> list[Path]:
    return sorted((ROOT / folder).rglob("*.py"))


def imported(path: Path) -> set[str]:
    """Every module name ``path`` imports (absolute imports only: the code uses no others)."""
    names: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.Import):
            names.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom):
            assert node.level == 0, f"{path}: relative import"
            names.add(node.module or "")
            names.update(f"{node.module}.{alias.name}" for alias in node.names)
    return names


def layer(path: Path) -> str:
    """The layer of a module of service/: its sub-package, or the module's own name."""
    parts = path.relative_to(ROOT / "service").parts
    return parts[0] if len(parts) > 1 else Path(parts[0]).stem


@pytest.mark.parametrize("path", modules("service"), ids=lambda p: str(p.relative_to(ROOT)))
def test_a_service_module_imports_only_from_the_layers_below_it(path: Path) -> None:
    own = layer(path)
    if own == "__init__":
        return
    assert own in ALLOWED, f"{own}: a layer that the layer table does not know"
    for name in imported(path):
        if not name.startswith("turncal.service."):
            continue
        target = name.removeprefix("turncal.service.").split(".")[0]
        assert target == own or target in ALLOWED[own], f"{path.name} ({own}) imports {name}"


@pytest.mark.parametrize("path", modules("drivers"), ids=lambda p: str(p.relative_to(ROOT)))
def test_drivers_import_nothing_of_the_service(path: Path) -> None:
    for name in imported(path):
        assert not name.startswith(("turncal.service", "service")), f"{path} imports {name}"
        assert not name.startswith("drivers"), f"{path} imports {name} (use turncal.drivers)"


@pytest.mark.parametrize(
    "path", [*modules("client"), *modules("examples")], ids=lambda p: str(p.relative_to(ROOT))
)
def test_the_client_and_its_examples_import_only_the_client(path: Path) -> None:
    for name in imported(path):
        if name.startswith(("turncal", "service", "drivers")):
            assert name.startswith("turncal.client"), f"{path} imports {name}"


def test_the_wheel_lists_every_package_folder() -> None:
    """pyproject's packages are exactly the folders with an __init__.py, under their names."""
    config = tomllib.loads((ROOT / "pyproject.toml").read_text(encoding="utf-8"))["tool"]
    mapping = config["setuptools"]["package-dir"]
    folders = {folder: name for name, folder in mapping.items()}
    found = set()
    for folder, name in folders.items():
        for init in (ROOT / folder).rglob("__init__.py"):
            relative = init.parent.relative_to(ROOT / folder).parts
            found.add(".".join((name, *relative)))
    assert sorted(config["setuptools"]["packages"]) == sorted(found)
