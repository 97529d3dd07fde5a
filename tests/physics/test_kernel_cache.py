"""numba's cache of the package's kernels notices an edit of any compiled source, not only of the kernel's file."""

from __future__ import annotations

import ast
import shutil
from pathlib import Path

import pneutele_gym  # noqa: F401  (installs the locators)
from pneutele_gym import _kernel_cache as kc

PACKAGE = Path(pneutele_gym.__file__).resolve().parent


def test_a_kernel_of_the_package_is_stamped_with_the_fingerprint():
    from pneutele_gym.physics import trig, valve

    for disp in (trig.sin_cos, valve.mass_flows_branch):
        ours, stamp = kc.cache_stamp(disp)
        assert ours, disp
        assert stamp[1] == kc.package_fingerprint() == kc.fingerprint()


def test_a_function_outside_the_package_keeps_numbas_own_locator():
    from numba import njit

    @njit(cache=True)
    def outside(x):  # defined in this test file, outside the package
        return x + 1.0

    ours, stamp = kc.cache_stamp(outside)
    assert not ours and kc.package_fingerprint() not in repr(stamp)


def test_an_edit_of_a_compiled_source_changes_the_fingerprint_and_of_the_command_line_does_not(tmp_path: Path):
    root = tmp_path / "pkg"
    shutil.copytree(PACKAGE, root, ignore=shutil.ignore_patterns("__pycache__"))
    before = kc.fingerprint(root)
    assert before == kc.fingerprint(PACKAGE)
    # an index constant a kernel folds, in a module that is not the kernel's own file
    path = root / "_indices.py"
    path.write_text(path.read_text().replace("X_XS: Final = 0", "X_XS: Final = 1"))
    edited = kc.fingerprint(root)
    assert edited != before
    (root / "cli.py").write_text((root / "cli.py").read_text() + "\n# a comment\n")
    assert kc.fingerprint(root) == edited


def _imports(tree: ast.Module, module: str, is_package: bool) -> set[str]:
    out: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out |= {a.name for a in node.names}
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = module.split(".") if is_package else module.split(".")[:-1]
                base = base[: len(base) - (node.level - 1)]
                target = ".".join(base + ([node.module] if node.module else []))
            else:
                target = node.module or ""
            out.add(target)
            out |= {f"{target}.{a.name}" for a in node.names}
    return {m for m in out if m.startswith("pneutele_gym")}


def test_no_compiled_module_reads_a_module_left_out_of_the_fingerprint():
    """The modules left out (kc.PYTHON_ONLY) are not imported, directly or through other modules, by any module that
    defines a compiled function: a kernel reads only the globals of what its module imports."""
    mods: dict[str, tuple[Path, ast.Module]] = {}
    for p in PACKAGE.rglob("*.py"):
        if "__pycache__" in p.parts:
            continue
        parts = p.relative_to(PACKAGE.parent).with_suffix("").parts
        name = ".".join(parts[:-1] if parts[-1] == "__init__" else parts)
        mods[name] = (p, ast.parse(p.read_text(encoding="utf-8")))
    covered = {str(p) for p in kc.compiled_sources()}
    left_out = {m for m, (p, _) in mods.items() if str(p) not in covered}
    assert "pneutele_gym.cli" in left_out and "pneutele_gym.physics.integrator" not in left_out
    compiled = {m for m, (p, _) in mods.items() if "njit" in p.read_text() or "compiled" in p.read_text()}
    seen: set[str] = set()
    todo = [m for m in compiled if m not in left_out]
    while todo:
        m = todo.pop()
        if m in seen or m not in mods:
            continue
        seen.add(m)
        p, tree = mods[m]
        todo += [t for t in _imports(tree, m, p.name == "__init__.py") if t in mods]
    assert not (seen & left_out), f"compiled code reads modules left out of the fingerprint: {sorted(seen & left_out)}"
