"""numba's on-disk cache, made to notice an edit anywhere in the compiled code of the package.

numba stamps a cached kernel with its own source file only: an edit of a function inlined into it from another
module, or of a module-level constant it folded (an index of ``_indices.py``, a parameter default), leaves the
cached machine code of the caller in place, and the next process runs the old code without a word. Measured: a
checkout whose ``__pycache__`` had been filled by an earlier commit gave the paper-step SMC loop lambda_1 =
-0.0723 over 1000 s, the same commit compiled afresh -0.0753 (``python -m scripts.bench_stability smc
--no-twin``).

:func:`install` puts locators in front of numba's own for the functions defined in this package: they keep
numba's cache folders (``NUMBA_CACHE_DIR``, the module's ``__pycache__``, the user-wide folder for a read-only
install) and add to each kernel's stamp a fingerprint of every source file compiled code can read
(:data:`COMPILED_SOURCES`), so that an edit of any of them recompiles every kernel of the package once. It is
installed when ``pneutele_gym`` is imported, before any module defines a kernel. The pure-Python modules outside
:data:`COMPILED_SOURCES` are left out of the fingerprint (editing the command line does not recompile the
physics); ``tests/physics/test_kernel_cache.py`` checks that no compiled module imports one of them.
"""

from __future__ import annotations

import hashlib
from pathlib import Path
from typing import Any

PACKAGE = Path(__file__).resolve().parent
#: The package's modules that no compiled function reads (pure Python above the kernels), relative to the package.
PYTHON_ONLY = ("cli.py", "ray_tasks.py", "stability/cli.py", "stability/plot.py")
_fingerprint: str | None = None


def compiled_sources(root: Path = PACKAGE) -> list[Path]:
    """The source files of the package under ``root`` whose content the fingerprint covers (sorted)."""
    skip = [root / p for p in PYTHON_ONLY]
    return sorted(p for p in root.rglob("*.py")
                  if "__pycache__" not in p.parts and not any(p == s or s in p.parents for s in skip))


def fingerprint(root: Path = PACKAGE) -> str:
    """SHA-256 of the paths (relative to ``root``) and contents of :func:`compiled_sources`."""
    h = hashlib.sha256()
    for p in compiled_sources(root):
        h.update(str(p.relative_to(root)).encode())
        h.update(b"\0")
        h.update(p.read_bytes())
        h.update(b"\0")
    return h.hexdigest()


def package_fingerprint() -> str:
    """:func:`fingerprint` of the installed package, computed once per process."""
    global _fingerprint
    if _fingerprint is None:
        _fingerprint = fingerprint()
    return _fingerprint


def _in_package(py_file: str) -> bool:
    try:
        return Path(py_file).resolve().is_relative_to(PACKAGE)
    except (OSError, ValueError):
        return False


def _locator(base: Any) -> type:
    def from_function(cls: Any, py_func: Any, py_file: str) -> Any:
        if not _in_package(py_file):
            return None  # not ours: numba's own locators take it
        return base.from_function.__func__(cls, py_func, py_file)

    def get_source_stamp(self: Any) -> Any:
        return (base.get_source_stamp(self), package_fingerprint())

    return type(f"Package{base.__name__}", (base,), {
        "from_function": classmethod(from_function), "get_source_stamp": get_source_stamp, "_pneutele": True})


def cache_stamp(dispatcher: Any) -> tuple[bool, Any]:
    """(whether the package's locator holds ``dispatcher``'s cache, the stamp its cache index is written with) of a
    function compiled with ``cache=True``."""
    locator = dispatcher._cache._impl.locator
    return bool(getattr(type(locator), "_pneutele", False)), locator.get_source_stamp()


def install() -> None:
    """Put the package's locators first in numba's list (once; a no-op where numba is not installed)."""
    try:
        from numba.core import caching
    except ImportError:  # pragma: no cover (numba is a dependency)
        return
    impl: Any = caching.CacheImpl
    if any(getattr(c, "_pneutele", False) for c in impl._locator_classes):
        return
    ours = [_locator(base) for base in (caching.UserProvidedCacheLocator, caching.InTreeCacheLocator,
                                        caching.UserWideCacheLocator)]
    impl._locator_classes[:0] = ours


__all__ = ["PYTHON_ONLY", "cache_stamp", "compiled_sources", "fingerprint", "install", "package_fingerprint"]
