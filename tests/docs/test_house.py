"""``agents/`` (training, learned policies) and ``baselines/`` (suite, tuning, benchmark) depend on the library and
not on each other.

Every module of the two packages is read with ``ast`` (imports inside functions count too, and so do
``importlib.import_module("...")`` / ``__import__("...")`` with a literal name): a module of one may import
``pneutele_gym`` and its own package, never the other one. What they share (the environment's name, the evaluation
seeds, the rollout and the metrics, the PID and the SMC bases with their tuned gains, run folders, Ray tasks) lives
in the library.
"""

from __future__ import annotations

import ast
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]
SIBLINGS = ("agents", "baselines")


def imported_packages(tree: ast.Module) -> list[tuple[str, int]]:
    """(top-level package, line) of every absolute import in ``tree``, literal dynamic imports included."""
    found: list[tuple[str, int]] = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            found += [(alias.name.split(".")[0], node.lineno) for alias in node.names]
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            found.append((node.module.split(".")[0], node.lineno))
        elif isinstance(node, ast.Call) and node.args and isinstance(node.args[0], ast.Constant) \
                and isinstance(node.args[0].value, str):
            func = node.func
            name = func.attr if isinstance(func, ast.Attribute) else func.id if isinstance(func, ast.Name) else ""
            if name in ("import_module", "__import__"):
                found.append((node.args[0].value.split(".")[0], node.lineno))
    return found


def cross_imports(package: str) -> list[str]:
    """``file:line imports other`` for every import of the other sibling package by a module of ``package``."""
    (other,) = (p for p in SIBLINGS if p != package)
    bad = []
    for path in sorted((REPO / package).rglob("*.py")):
        tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
        bad += [f"{path.relative_to(REPO)}:{line} imports {other}" for name, line in imported_packages(tree)
                if name == other]
    return bad


def test_the_scanner_sees_every_kind_of_import():
    tree = ast.parse(
        "import baselines.suite\n"
        "from agents.config import ENV_ID\n"
        "def f():\n"
        "    from baselines import tune\n"
        "    importlib.import_module('agents.train')\n"
        "    __import__('baselines')\n"
        "from . import sibling\n"
    )
    assert imported_packages(tree) == [("baselines", 1), ("agents", 2), ("baselines", 4), ("agents", 5),
                                       ("baselines", 6)]


def test_the_scan_reads_both_packages():
    # a scan that reads nothing would pass the tests below: both packages import the library
    for package in SIBLINGS:
        names = {name for path in (REPO / package).rglob("*.py")
                 for name, _ in imported_packages(ast.parse(path.read_text(encoding="utf-8")))}
        assert "pneutele_gym" in names and package in names, package


def test_agents_never_import_baselines():
    bad = cross_imports("agents")
    assert not bad, "agents/ must not depend on baselines/ (move what they share into pneutele_gym): " + \
        "; ".join(bad)


def test_baselines_never_import_agents():
    bad = cross_imports("baselines")
    assert not bad, "baselines/ must not depend on agents/ (move what they share into pneutele_gym): " + \
        "; ".join(bad)
