"""Where the commands write: output paths checked before anything is computed, and defaults that never overwrite.

Every command of the package (``pneutele demo``, ``pneutele map``, ``pneutele stability ...``) and the scripts
resolve their output files here, *before* the computation starts, so that a bad path costs nothing and loses no
result:

* :func:`resolve_file` turns what a user typed into the file it names: an existing directory, or a name ending
  in ``/``, receives the default file name inside it; a name without an extension gets the default suffix; a
  wrong extension is refused (naming the ones allowed);
* :func:`check_writable` creates the missing parent directories and checks that the file can be written there;
* :func:`fresh_path` is a default that never overwrites: ``runs/<folder>/<stem>-<UTC time>.<ext>``, with ``-2``,
  ``-3``, ... appended should that name exist already.

Each raises :class:`OutputPathError` (a ``ValueError``) whose message says what is wrong with the path.
"""

from __future__ import annotations

import os
import time
from collections.abc import Sequence
from pathlib import Path

IMAGE_SUFFIXES = (".png", ".pdf", ".svg", ".jpg", ".jpeg")
RUNS = Path("runs")


class OutputPathError(ValueError):
    """An output path that cannot be written (the message says why)."""


def resolve_file(text: str, default_name: str, suffixes: Sequence[str]) -> Path:
    """The file that ``text`` names (see the module docstring); ``default_name`` has one of ``suffixes``."""
    if not text or not text.strip():
        raise OutputPathError("must name a file or a directory, got ''")
    path = Path(text)
    if text.endswith(("/", os.sep)) or path.is_dir():
        return path / default_name
    if path.suffix == "":
        return path.with_suffix(Path(default_name).suffix)
    if path.suffix.lower() not in tuple(s.lower() for s in suffixes):
        raise OutputPathError(f"{text!r}: the file type must be one of {', '.join(suffixes)} (or no extension), "
                              f"got {path.suffix!r}")
    return path


def check_writable(path: Path) -> Path:
    """``path``, with its parent directories created, once it is known that the file can be written there."""
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise OutputPathError(f"cannot create the folder {str(path.parent)!r}: {exc.strerror or exc}") from None
    if path.is_dir():
        raise OutputPathError(f"{str(path)!r} is a directory")
    # tried, not guessed from permission bits (root passes those everywhere, /proc and read-only mounts refuse)
    existed = path.exists()
    try:
        if existed:
            with path.open("ab"):
                pass
        else:
            os.close(os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o644))
            path.unlink()
    except OSError as exc:
        where = str(path) if existed else str(path.parent)
        raise OutputPathError(f"cannot write {str(path)!r} ({exc.strerror or exc} in {where!r})") from None
    return path


def prepare_file(text: str, default_name: str, suffixes: Sequence[str]) -> Path:
    """:func:`resolve_file` then :func:`check_writable`."""
    return check_writable(resolve_file(text, default_name, suffixes))


def fresh_path(folder: str | Path, stem: str, suffix: str, root: Path = RUNS) -> Path:
    """``root/folder/<stem>-<YYYYmmdd-HHMMSS>suffix`` (UTC), a name no file has yet (``-2``, ``-3``, ... if needed).

    Only the name is chosen here; nothing is created.
    """
    base = Path(root) / folder
    stamp = time.strftime("%Y%m%d-%H%M%S", time.gmtime())
    candidate = base / f"{stem}-{stamp}{suffix}"
    k = 2
    while candidate.exists():
        candidate = base / f"{stem}-{stamp}-{k}{suffix}"
        k += 1
    return candidate


def fresh_folder(folder: str | Path, stem: str, root: Path = RUNS) -> Path:
    """A new, empty folder ``root/folder/<stem>-<YYYYmmdd-HHMMSS>`` (``-2``, ... if taken), created."""
    while True:
        path = fresh_path(folder, stem, "", root)
        try:
            path.mkdir(parents=True, exist_ok=False)
        except FileExistsError:  # taken between the check and the creation: the next name
            continue
        return path


__all__ = ["IMAGE_SUFFIXES", "OutputPathError", "check_writable", "fresh_folder", "fresh_path", "prepare_file",
           "resolve_file"]
