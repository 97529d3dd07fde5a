"""Repository-root conftest: its presence puts the repository root on ``sys.path`` for the whole test session.

pytest (default ``prepend`` import mode) inserts the directory of a root-level ``conftest.py`` into ``sys.path``,
so ``tests/`` can import the ``agents`` and ``baselines`` packages, which are run from the repository root and not
installed (docs/learning.md). ``python -m pytest`` from the root adds it too; ``.venv/bin/pytest`` needs this file
(or ``pythonpath = ["."]`` in pytest's configuration).
"""
