"""Start-up: numba's cache holds (a second process compiles nothing), an import compiles nothing, and the compile
accounting of :mod:`pneutele_gym.physics.jit` counts what numba compiles."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
from numba import njit

from pneutele_gym.physics.jit import compile_count, compile_notice, compile_seconds

ROOT = Path(__file__).resolve().parents[2]

#: A new process: import, make + reset + step of the single env; prints numba's compile count and seconds.
FIRST_STEP = (
    "import json, gymnasium as gym, pneutele_gym\n"
    "from pneutele_gym.physics.jit import compile_count, compile_seconds\n"
    "after_import = compile_count()\n"
    "env = gym.make('PneumaticTeleop-v0', action_mode='direct')\n"
    "env.reset(seed=0); env.step(env.action_space.sample())\n"
    "print(json.dumps({'import': after_import, 'total': compile_count(), 'seconds': compile_seconds()}))\n"
)


def _run(code: str) -> dict[str, float]:
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT, timeout=1800,
                         env=dict(os.environ, PNEUTELE_COMPILE_NOTICE_AFTER="-1"))
    assert out.returncode == 0, out.stderr[-3000:]
    return json.loads(out.stdout.strip().splitlines()[-1])  # type: ignore[no-any-return]


def test_a_second_process_compiles_nothing():
    """The first process fills numba's cache (if this session or an earlier run has not already); the second
    must load everything it needs from it: not one compile event."""
    first = _run(FIRST_STEP)
    assert first["import"] == 0  # importing the package compiles nothing
    second = _run(FIRST_STEP)
    assert second == {"import": 0, "total": 0, "seconds": 0.0}, (first, second)


def test_compile_accounting_counts_a_new_compilation():
    @njit  # not cached: a new function for this test, so numba must compile it here
    def f(x):
        return 2.0 * x + 1.0

    n0, s0 = compile_count(), compile_seconds()
    with compile_notice("a test function"):
        assert f(np.float64(1.0)) == 3.0
    assert compile_count() >= n0 + 1
    assert compile_seconds() > s0
    n1, s1 = compile_count(), compile_seconds()
    assert f(np.float64(2.0)) == 5.0  # compiled already: nothing new
    assert (compile_count(), compile_seconds()) == (n1, s1)


def test_a_long_compilation_prints_one_line_on_stderr():
    """With the notice's delay at 0 s, two compilations in one process print the notice once, naming a function."""
    code = (
        "import numpy as np\n"
        "from numba import njit\n"
        "import pneutele_gym.physics.jit\n"
        "@njit\n"
        "def f(a):\n"
        "    s = 0.0\n"
        "    for i in range(a.shape[0]):\n"
        "        s += np.sin(a[i]) * np.cos(a[i])\n"
        "    return s\n"
        "@njit\n"
        "def g(a):\n"
        "    return f(a) + np.tanh(a).sum()\n"
        "print(f(np.ones(3)) + g(np.ones(3)))\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=600,
                         env=dict(os.environ, PNEUTELE_COMPILE_NOTICE_AFTER="0"))
    assert out.returncode == 0, out.stderr[-2000:]
    lines = [ln for ln in out.stderr.splitlines() if ln.startswith("pneutele-gym: compiling")]
    assert len(lines) == 1, out.stderr
    assert "__main__." in lines[0] and "once" in lines[0]
