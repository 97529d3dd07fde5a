"""Studies, figures and benchmarks of the repository, each a module run from the repository root::

    .venv/bin/python -m scripts.bench --quick

Run so, the root is first on ``sys.path``: the scripts import this repository's ``pneutele_gym`` (also installed,
editable, by ``make setup``), its ``agents`` and ``baselines`` packages (not installed) and each other as
``scripts.<name>``, without editing ``sys.path``.
"""
