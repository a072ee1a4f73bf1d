"""The folder tree is the architecture: imports run one way, and modules stay one topic each.

Inside ``monitor`` the stages may import only what lies below them::

    physics <- identification, detection, discovery <- iotools (the edges), datasets, reports, store

(``errors`` and ``times`` are the foundation everyone uses). ``monitor`` never imports
``pipelines`` (the wiring and the commands sit above it).
"""
import ast
from pathlib import Path

import pytest

from tests.helpers import REPO

#: Subpackages (and top-level modules) of monitor each part may import.
ALLOWED = {
    "errors": set(),
    "times": set(),
    "physics": {"errors"},
    "identification": {"errors", "times", "physics"},
    "detection": {"errors", "times", "physics", "identification"},
    "discovery": {"errors", "times", "physics", "identification"},
    "iotools": {"errors", "times", "physics", "identification", "detection", "discovery"},
    "store": {"errors", "times", "iotools"},
    "reports": {"errors", "times", "physics", "identification", "detection", "discovery", "iotools"},
    "datasets": {"errors", "times", "physics", "identification", "detection", "discovery", "iotools"},
}
MODULES = sorted(p for p in (REPO / "monitor").rglob("*.py") if p.name != "__main__.py")


def _part(path: Path) -> str:
    """The subpackage (or top-level module) of ``monitor`` a file belongs to."""
    rel = path.relative_to(REPO / "monitor").with_suffix("")
    return rel.parts[0]


def _imports(path: Path) -> set[str]:
    names = set()
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            names.add(node.module)
        elif isinstance(node, ast.Import):
            names.update(alias.name for alias in node.names)
    return names


@pytest.mark.parametrize("path", [p for p in MODULES if p.parent != REPO / "monitor"], ids=lambda p: str(p.relative_to(REPO)))
def test_a_stage_imports_only_what_lies_below_it(path):
    part = _part(path)
    used = {name.split(".")[1] for name in _imports(path) if name.startswith("monitor.") and name.count(".") >= 1}
    assert used - {part} <= ALLOWED[part], f"{part} may not import {sorted(used - {part} - ALLOWED[part])}"


@pytest.mark.parametrize("path", MODULES, ids=lambda p: str(p.relative_to(REPO)))
def test_monitor_never_imports_the_wiring(path):
    assert not {name for name in _imports(path) if name == "pipelines" or name.startswith("pipelines.")}


def test_every_part_is_listed():
    assert {_part(p) for p in MODULES} - {"__init__"} == set(ALLOWED)


@pytest.mark.parametrize("path", sorted((REPO / "monitor").rglob("*.py")) + sorted((REPO / "pipelines").rglob("*.py")),
                         ids=lambda p: str(p.relative_to(REPO)))
def test_modules_stay_one_topic(path):
    """A module is a few hundred lines; one over 600 does more than one thing."""
    assert len(path.read_text(encoding="utf-8").splitlines()) <= 600
