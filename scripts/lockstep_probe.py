"""Would a lockstep kernel (several copies of the plant advanced together) pay? A measurement on this machine.

The vector environment steps its copies one after another; its cost is dominated by the plant's right-hand side
(``physics.plant.plant_rhs_branch``, 4 per RK4 step, about 3.5 RK4 steps per copy and control period). This probe
measures the cost per copy and right-hand side three ways, on identical inputs taken from a stepped vector env
(its copies' states, commands, plants, scenarios and stage-time rows):

(a) ``scalar``: copy after copy, the package's own ``plant_rhs_branch`` (today's way);
(b) ``lockstep B``: the same right-hand side re-implemented over a block of B copies in structure-of-arrays
    layout (every quantity a length-B row of one workspace, the lane loop innermost, branch-free selects for the
    orifice law's choked/subsonic/zero branches, the end stops and the contact), written for LLVM's loop vectorizer;
    exp and tanh stay scalar, one per lane (the package's inlined ``physics/elementary.py`` functions, as in (a);
    numba has no SVML here, see below), everything else is vector code;
    checked bit for bit against (a) on every input;
(c) ``interleaved K``: K = 2 or 4 copies per loop iteration, the package's scalar code (more independent work for
    the out-of-order core).

The right-hand sides of (a)-(c) are independent of each other, so the core overlaps consecutive ones; in the
integrator each RK4 stage waits for the slope before it. ``chained`` runs (a) with that dependency (the state
``x + 0 k_prev``: the same values, each call waiting for its copy's previous one) and ``chained interl. 2`` two
such chains advanced together. Also measured: ``scalar alternating`` (the copies alternate from call to call instead
of one copy's calls coming together: harder on the branch predictor), ``scalar npy-err`` (compiled with
``error_model="numpy"``) and ``lockstep 8 noSIMD`` (the lockstep code with numba's default error model, which keeps
LLVM from vectorizing it: branch-free scalar code).

Two things keep LLVM from vectorizing such lane loops under numba's defaults (found with LLVM's pass remarks): the
ZeroDivisionError check numba puts on every float division under ``error_model="python"`` is an early exit from
the loop, and a loop with a constant trip count below 16 is fully unrolled instead of vectorized (numba leaves
LLVM's SLP vectorizer off). The lockstep kernels are compiled with ``error_model="numpy"`` and get their trip count
at run time. No fast-math: the lanes do the scalar code's operations in its order, so the results are the same bits.

For each it reports instructions per copy-RHS (callgrind, in a child process compiled for a common target,
``haswell``, in its own numba cache: valgrind does not know every instruction of this host) and ns per copy-RHS in
the calling thread (best of several rounds, with the spread of the rounds: the machine is shared), and counts the
vector instructions numba emitted (``inspect_asm``). It also measures the distribution of RK4 steps per period per
copy (``work[:, ROW_COUNTS, 1]``) and what a lockstep block would pay if every lane had to run the block's largest
count (masked lanes), and the instructions of a whole copy-step (``vector_step_serial``) for the Amdahl bound.

Usage: ``PYTHONPATH=$PWD .venv/bin/python scripts/lockstep_probe.py [--quick] [--no-callgrind] [--json FILE]``.
``--quick`` takes fewer copies and rounds and counts no instructions (callgrind alone needs about a minute). The
first run after an edit of this file compiles everything, for the host and for ``haswell`` (into
/tmp/lockstep_probe_cache): several minutes on a loaded machine; later runs take under 3 minutes (``--quick`` under
1). Progress goes to stderr, the table and the conclusion to stdout.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import re
import subprocess
import sys
import tempfile
import time
from typing import Any

import numpy as np
from numba import njit

from pneutele_gym.params import (
    P_A,
    P_B,
    P_L,
    P_V0,
    P_alpha_gamma_A,
    P_b,
    P_b_m,
    P_choked_gain,
    P_F_c,
    P_F_s,
    P_gamma_RT,
    P_inv_M,
    P_inv_m_m,
    P_inv_tau,
    P_inv_v_sv,
    P_K_fs,
    P_k_m,
    P_K_v,
    P_n_sub,
    P_P_a,
    P_P_s,
    P_sigma_0,
    P_sigma_1,
    P_subsonic_gain,
    P_w,
)
from pneutele_gym.physics.elementary import exp_nonpositive
from pneutele_gym.physics.elementary import tanh as elementary_tanh
from pneutele_gym.physics.integrator import EXT_A, EXT_FE, EXT_FH, EXT_H, EXT_R, ROW_COUNTS
from pneutele_gym.physics.loads import (
    S_B_H,
    S_D_ENV,
    S_FM_HELD,
    S_FM_VALUE,
    S_K_ENV,
    S_K_H,
    S_ONE_SIDED,
    S_R_MASTER,
    S_V_REF,
    S_X_C,
)
from pneutele_gym.physics.plant import plant_rhs_branch
from pneutele_gym.physics.state import NX, X_P1, X_P2, X_VM, X_VS, X_XM, X_XS, X_XV, X_Z

HASWELL = {
    "NUMBA_CPU_NAME": "haswell",
    "NUMBA_CPU_FEATURES": "+avx,+avx2,+fma,+sse4.2,+popcnt,+bmi,+bmi2,+lzcnt,+cmov,+f16c,+movbe,+sse4.1,+ssse3,+sse3",
    "NUMBA_CACHE_DIR": "/tmp/lockstep_probe_cache",
}
BLOCKS = (4, 8, 16)
#: numba's private option the package's kernels are compiled with (``physics.jit``): no reference counting
NO_REFCOUNT: dict[str, Any] = {"_nrt": False}
INTERLEAVE = (2, 4)

# ---------------------------------------------------------------------------------------------------------------
# Inputs: the rows the right-hand side reads, per input m = (round r, copy i)
# ---------------------------------------------------------------------------------------------------------------

#: parameters and scenario entries the right-hand side reads, in the order of the lockstep's parameter block
PAR_USED = (P_A, P_V0, P_L, P_b, P_choked_gain, P_subsonic_gain, P_P_s, P_P_a, P_w, P_inv_v_sv, P_F_c, P_F_s,
            P_sigma_0, P_sigma_1, P_B, P_inv_M, P_gamma_RT, P_alpha_gamma_A, P_K_v, P_inv_tau, P_K_fs, P_b_m, P_k_m,
            P_inv_m_m)
SCEN_USED = (S_K_H, S_B_H, S_K_ENV, S_X_C, S_D_ENV, S_ONE_SIDED, S_V_REF, S_FM_HELD, S_FM_VALUE, S_R_MASTER)
(Q_A, Q_V0, Q_L, Q_b, Q_CG, Q_SG, Q_PS, Q_PA, Q_W, Q_IVSV, Q_FC, Q_FS, Q_S0, Q_S1, Q_B, Q_IM, Q_GRT, Q_AGA, Q_KV,
 Q_ITAU, Q_KFS, Q_BM, Q_KM, Q_IMM) = range(len(PAR_USED))
(Q_KH, Q_BH, Q_KENV, Q_XC, Q_DENV, Q_ONE, Q_VREF, Q_HELD, Q_FMV, Q_RMAS) = range(len(PAR_USED),
                                                                               len(PAR_USED) + len(SCEN_USED))
N_PB = len(PAR_USED) + len(SCEN_USED)
# rows of the lockstep workspace (each B long): the state, the stage row's samples, the command, the branch flag,
# the libm arguments and results, the outputs
W_X = 0  # NX rows of the state
W_AT, W_HT, W_RT, W_FH, W_FE, W_U, W_FWD = NX, NX + 1, NX + 2, NX + 3, NX + 4, NX + 5, NX + 6
W_EARG, W_TARG, W_EXP, W_TANH = NX + 7, NX + 8, NX + 9, NX + 10
W_DX = NX + 11  # NX rows of dx/dt
W_FEXT, W_FHO, W_FF = 2 * NX + 11, 2 * NX + 12, 2 * NX + 13
N_W = 2 * NX + 14


def collect_inputs(n_copies: int, n_steps: int, n_rounds: int, seed: int) -> dict[str, np.ndarray]:
    """Step a vector env with random actions and take its copies' states, commands and stage rows at the last
    ``n_rounds`` steps (one stage row each, cycling through the period's rows), with their plants and scenarios;
    and the RK4 steps each copy took in each of the ``n_steps`` periods."""
    import gymnasium as gym

    import pneutele_gym  # noqa: F401 (registers the environment)

    venv = gym.make_vec("PneumaticTeleop-v0", num_envs=n_copies, vectorization_mode="vector_entry_point")
    venv.reset(seed=seed)
    venv.action_space.seed(seed)
    b: Any = venv.unwrapped
    bufs, drives = b._bufs, b._drives
    n_rows = bufs.ext.shape[1]
    X = np.zeros((n_rounds, n_copies, NX))
    ROWS = np.zeros((n_rounds, n_copies, 5))
    U = np.zeros((n_rounds, n_copies))
    counts = np.zeros((n_steps, n_copies))
    prev = bufs.work[:, ROW_COUNTS, 1].copy()
    for k in range(n_steps):
        venv.step(venv.action_space.sample())
        now = bufs.work[:, ROW_COUNTS, 1].copy()
        counts[k] = now - prev
        prev = now
        r = k - (n_steps - n_rounds)
        if r >= 0:
            X[r] = bufs.x
            j = r % n_rows
            for c, col in enumerate((EXT_A, EXT_H, EXT_R, EXT_FH, EXT_FE)):
                ROWS[r, :, c] = bufs.ext[:, j, col]
            U[r] = bufs.ctl[:, 2]
    PAR = np.ascontiguousarray(drives.par)
    SCEN = np.ascontiguousarray(drives.scen)
    step_ns = time_step(b)
    venv.close()
    if not np.all(PAR[:, P_n_sub] == 2.0):
        raise SystemExit("the lockstep re-implementation covers the subsonic exponent 2 only")
    return {"X": X, "ROWS": ROWS, "U": U, "FWD": X[:, :, X_XV] >= 0.0, "PAR": PAR, "SCEN": SCEN, "counts": counts,
            "step_ns": np.array(step_ns)}


def step_args(b: Any) -> tuple[Any, ...]:
    """The arguments of ``vector_step_serial`` for the vector env ``b``, with random actions."""
    b._actions[:] = np.random.default_rng(0).uniform(-1.0, 1.0, b._actions.shape[0])
    return (b._all_copies, b._actions, b._ks, b._bufs, b._drives, b.template.model, b._out)


def time_step(b: Any, rounds: int = 7, steps: int = 5) -> list[float]:
    """ns per copy-step of ``vector_step_serial`` (the whole step in the calling thread), one value per round."""
    from pneutele_gym.envs.vector_env import vector_step_serial

    args = step_args(b)
    vector_step_serial(*args)
    out = []
    for _ in range(rounds):
        t0 = time.perf_counter()
        for _ in range(steps):
            vector_step_serial(*args)
        out.append((time.perf_counter() - t0) / (steps * b._actions.shape[0]) * 1e9)
    return out


def soa_blocks(inp: dict[str, np.ndarray], B: int) -> tuple[np.ndarray, np.ndarray]:
    """The lockstep's layout: per block of B consecutive copies of a round, one workspace (``N_W`` rows of B) with
    the inputs filled in, and per block of copies one parameter block (``N_PB`` rows of B)."""
    X, ROWS, U, FWD, PAR, SCEN = (inp[k] for k in ("X", "ROWS", "U", "FWD", "PAR", "SCEN"))
    n_rounds, n = U.shape
    nb = n // B
    W = np.zeros((n_rounds, nb, N_W, B))
    for q in range(NX):
        W[:, :, W_X + q, :] = X[:, :, q].reshape(n_rounds, nb, B)
    for c, row in enumerate((W_AT, W_HT, W_RT, W_FH, W_FE)):
        W[:, :, row, :] = ROWS[:, :, c].reshape(n_rounds, nb, B)
    W[:, :, W_U, :] = U.reshape(n_rounds, nb, B)
    W[:, :, W_FWD, :] = FWD.reshape(n_rounds, nb, B)
    PB = np.zeros((nb, N_PB, B))
    for c, p in enumerate(PAR_USED):
        PB[:, c, :] = PAR[:, p].reshape(nb, B)
    for c, s in enumerate(SCEN_USED):
        PB[:, len(PAR_USED) + c, :] = SCEN[:, s].reshape(nb, B)
    return W.reshape(n_rounds * nb, N_W * B), PB.reshape(nb, N_PB * B)


# ---------------------------------------------------------------------------------------------------------------
# (a) scalar and (c) interleaved: the package's right-hand side
# ---------------------------------------------------------------------------------------------------------------


@njit(cache=True, inline="always")
def _one(X, U, FWD, ROWS, PAR, SCEN, DX, F, r, i):
    row = ROWS[r, i]
    fe, fh, ff = plant_rhs_branch(X[r, i], U[r, i], PAR[i], SCEN[i], row[0], row[1], row[2], row[3], row[4], True,
                                  FWD[r, i], DX[r, i])
    F[r, i, 0] = fe
    F[r, i, 1] = fh
    F[r, i, 2] = ff


@njit(cache=True, **NO_REFCOUNT)
def rhs_scalar(X, U, FWD, ROWS, PAR, SCEN, DX, F, reps):
    """(a): every input once per rep, copy after copy, each copy's inputs one after another (as the kernel calls
    one copy's right-hand sides, 4 per RK4 step, before the next copy's)."""
    n_rounds, n = U.shape
    for _ in range(reps):
        for i in range(n):
            for r in range(n_rounds):
                _one(X, U, FWD, ROWS, PAR, SCEN, DX, F, r, i)


@njit(cache=True, **NO_REFCOUNT)
def rhs_scalar_alternating(X, U, FWD, ROWS, PAR, SCEN, DX, F, reps):
    """(a) with the copies alternating from one right-hand side to the next (round by round), so that the branches
    of consecutive calls follow different copies' states: what the branch predictor faces in a kernel that does not
    keep one copy's right-hand sides together."""
    n_rounds, n = U.shape
    for _ in range(reps):
        for r in range(n_rounds):
            for i in range(n):
                _one(X, U, FWD, ROWS, PAR, SCEN, DX, F, r, i)


@njit(cache=True, error_model="numpy", **NO_REFCOUNT)
def rhs_scalar_numpy_errors(X, U, FWD, ROWS, PAR, SCEN, DX, F, reps):
    """(a) compiled with numba's ``error_model="numpy"``: no ZeroDivisionError check on the divisions."""
    n_rounds, n = U.shape
    for _ in range(reps):
        for i in range(n):
            for r in range(n_rounds):
                _one(X, U, FWD, ROWS, PAR, SCEN, DX, F, r, i)


@njit(cache=True, inline="always")
def _one_chained(X, U, FWD, ROWS, PAR, SCEN, DX, F, r, i, xt):
    """:func:`_one` on the state ``X[r, i] + 0 * (the copy's previous dx)``: the same value, but each right-hand
    side waits for the previous one of its copy, as an RK4 stage waits for the slope before it (the integrator's
    ``xt = x + c k``)."""
    x = X[r, i]
    prev = DX[r - 1 if r > 0 else DX.shape[0] - 1, i]
    for q in range(NX):
        xt[q] = x[q] + 0.0 * prev[q]
    row = ROWS[r, i]
    fe, fh, ff = plant_rhs_branch(xt, U[r, i], PAR[i], SCEN[i], row[0], row[1], row[2], row[3], row[4], True,
                                  FWD[r, i], DX[r, i])
    F[r, i, 0] = fe
    F[r, i, 1] = fh
    F[r, i, 2] = ff


@njit(cache=True, **NO_REFCOUNT)
def rhs_chained(X, U, FWD, ROWS, PAR, SCEN, DX, F, reps, XT):
    """(a) with each copy's right-hand sides chained (:func:`_one_chained`): latency-bound, as in the integrator."""
    n_rounds, n = U.shape
    for _ in range(reps):
        for i in range(n):
            for r in range(n_rounds):
                _one_chained(X, U, FWD, ROWS, PAR, SCEN, DX, F, r, i, XT[0])


@njit(cache=True, **NO_REFCOUNT)
def rhs_chained_interleaved2(X, U, FWD, ROWS, PAR, SCEN, DX, F, reps, XT):
    """(c) on chained right-hand sides: two copies' chains advanced together, one link of each per iteration."""
    n_rounds, n = U.shape
    for _ in range(reps):
        for i in range(0, n, 2):
            for r in range(n_rounds):
                _one_chained(X, U, FWD, ROWS, PAR, SCEN, DX, F, r, i, XT[0])
                _one_chained(X, U, FWD, ROWS, PAR, SCEN, DX, F, r, i + 1, XT[1])


@njit(cache=True, **NO_REFCOUNT)
def rhs_interleaved2(X, U, FWD, ROWS, PAR, SCEN, DX, F, reps):
    """(c), K = 2: two copies per loop iteration."""
    n_rounds, n = U.shape
    for _ in range(reps):
        for i in range(0, n, 2):
            for r in range(n_rounds):
                _one(X, U, FWD, ROWS, PAR, SCEN, DX, F, r, i)
                _one(X, U, FWD, ROWS, PAR, SCEN, DX, F, r, i + 1)


@njit(cache=True, **NO_REFCOUNT)
def rhs_interleaved4(X, U, FWD, ROWS, PAR, SCEN, DX, F, reps):
    """(c), K = 4: four copies per loop iteration."""
    n_rounds, n = U.shape
    for _ in range(reps):
        for i in range(0, n, 4):
            for r in range(n_rounds):
                _one(X, U, FWD, ROWS, PAR, SCEN, DX, F, r, i)
                _one(X, U, FWD, ROWS, PAR, SCEN, DX, F, r, i + 1)
                _one(X, U, FWD, ROWS, PAR, SCEN, DX, F, r, i + 2)
                _one(X, U, FWD, ROWS, PAR, SCEN, DX, F, r, i + 3)


# ---------------------------------------------------------------------------------------------------------------
# (b) lockstep: the same operations in the same order, per lane, branch-free
# ---------------------------------------------------------------------------------------------------------------


@njit(cache=True, inline="always")
def _flux(p_up, p_down, b, cg, sg):
    """``valve.orifice_flux`` (exponent 2) with every branch computed and selected."""
    bp = b * p_up
    choked = cg * p_up
    sub = sg * math.sqrt((p_up - p_down) * (p_up + p_down - 2.0 * bp))  # NaN where not selected: harmless
    rest = 0.0 if p_down >= p_up else sub
    return choked if p_down <= bp else rest


@njit(cache=True, inline="always")
def _signed(pa, pb, b, cg, sg):
    """``valve.signed_flux`` with selects."""
    ge = pa >= pb
    up = pa if ge else pb
    down = pb if ge else pa
    sign = 1.0 if ge else -1.0
    return sign * _flux(up, down, b, cg, sg)


def make_lockstep(B: int, simd: bool):
    """The lockstep right-hand side over blocks of ``B`` copies; ``nb`` (= ``B``) is its lane loops' trip count.

    Two things keep LLVM from vectorizing such loops under numba's defaults, and this function works around both:
    with ``error_model="python"`` every float division carries a ZeroDivisionError check, an early exit from the
    loop, and the loop vectorizer gives up (``simd=False`` keeps that model: the same code, not vectorized); and a
    loop with a constant trip count below 16 is fully unrolled instead of vectorized (numba leaves LLVM's SLP
    vectorizer off), so the trip count is passed at run time. The offsets ``row * B`` stay compile-time constants,
    so that LLVM sees that the workspace rows do not overlap."""

    @njit(cache=True, error_model="numpy" if simd else "python", **NO_REFCOUNT)
    def rhs_lockstep(W, PB, reps, nb):
        _ = simd  # (makes ``simd`` part of numba's cache key for this closure)
        n_w = W.shape[0]
        n_pb = PB.shape[0]
        for _ in range(reps):
            for blk in range(n_w):
                w = W[blk]
                p = PB[blk % n_pb]
                # 1: the libm calls' arguments (vector code)
                for k in range(nb):
                    v_s = w[(W_X + X_VS) * B + k]
                    q = v_s * p[Q_IVSV * B + k]
                    w[W_EARG * B + k] = -q * q
                    v = w[(W_X + X_VM) * B + k] if p[Q_RMAS * B + k] != 0.0 else v_s
                    w[W_TARG * B + k] = v / p[Q_VREF * B + k]
                # 2: exp and tanh per lane, the package's own (physics/elementary.py), as the scalar code calls them
                for k in range(nb):
                    w[W_EXP * B + k] = exp_nonpositive(w[W_EARG * B + k])
                    if w[W_RT * B + k] != 0.0:
                        w[W_TANH * B + k] = elementary_tanh(w[W_TARG * B + k])
                # 3: the rest (vector code)
                for k in range(nb):
                    x_s = w[(W_X + X_XS) * B + k]
                    v_s = w[(W_X + X_VS) * B + k]
                    P1 = w[(W_X + X_P1) * B + k]
                    P2 = w[(W_X + X_P2) * B + k]
                    x_v = w[(W_X + X_XV) * B + k]
                    z = w[(W_X + X_Z) * B + k]
                    x_m = w[(W_X + X_XM) * B + k]
                    v_m = w[(W_X + X_VM) * B + k]
                    A = p[Q_A * B + k]
                    V0 = p[Q_V0 * B + k]
                    L = p[Q_L * B + k]
                    V1 = V0 + A * x_s
                    V2 = V0 + A * (L - x_s)
                    # valve (eqs. 9, 10)
                    Ps = p[Q_PS * B + k]
                    Pa = p[Q_PA * B + k]
                    fwd = w[W_FWD * B + k] != 0.0
                    a1 = Ps if fwd else P1
                    b1 = P1 if fwd else Pa
                    a2 = P2 if fwd else Ps
                    b2 = Pa if fwd else P2
                    bb = p[Q_b * B + k]
                    cg = p[Q_CG * B + k]
                    sg = p[Q_SG * B + k]
                    phi1 = _signed(a1, b1, bb, cg, sg)
                    phi2 = _signed(a2, b2, bb, cg, sg)
                    wx = p[Q_W * B + k] * x_v
                    mdot1 = wx * phi1
                    mdot2 = wx * phi2
                    # environment force (loads.env_force_at)
                    h_t = w[W_HT * B + k]
                    r_t = w[W_RT * B + k]
                    xc = p[Q_XC * B + k]
                    contact = (p[Q_ONE * B + k] == 0.0) | (x_s > xc)
                    f_c = h_t - (p[Q_KENV * B + k] * (x_s - xc) + p[Q_DENV * B + k] * v_s)
                    f = f_c if contact else h_t
                    f_r = f - r_t * w[W_TANH * B + k]
                    f = f_r if r_t != 0.0 else f
                    F_ext = f + w[W_FE * B + k]
                    # LuGre (friction.lugre)
                    fc = p[Q_FC * B + k]
                    g = fc + (p[Q_FS * B + k] - fc) * w[W_EXP * B + k]
                    s0 = p[Q_S0 * B + k]
                    dz = v_s - s0 * abs(v_s) * z / g
                    F_f = s0 * z + p[Q_S1 * B + k] * dz
                    a_s = (A * (P1 - P2) + F_ext - F_f - p[Q_B * B + k] * v_s) * p[Q_IM * B + k]
                    stop = ((x_s <= 0.0) & (v_s <= 0.0) & (a_s < 0.0)) | ((x_s >= L) & (v_s >= 0.0) & (a_s > 0.0))
                    a_s = 0.0 if stop else a_s
                    grt = p[Q_GRT * B + k]
                    ag = p[Q_AGA * B + k] * v_s
                    inv_v1v2 = 1.0 / (V1 * V2)
                    w[(W_DX + X_XS) * B + k] = v_s
                    w[(W_DX + X_VS) * B + k] = a_s
                    w[(W_DX + X_P1) * B + k] = (grt * mdot1 - ag * P1) * (V2 * inv_v1v2)
                    w[(W_DX + X_P2) * B + k] = (-grt * mdot2 + ag * P2) * (V1 * inv_v1v2)
                    w[(W_DX + X_XV) * B + k] = (-x_v + p[Q_KV * B + k] * w[W_U * B + k]) * p[Q_ITAU * B + k]
                    w[(W_DX + X_Z) * B + k] = dz
                    F_h = w[W_AT * B + k] - p[Q_KH * B + k] * x_m - p[Q_BH * B + k] * v_m + w[W_FH * B + k]
                    w[(W_DX + X_XM) * B + k] = v_m
                    F_m = p[Q_KFS * B + k] * F_ext if p[Q_HELD * B + k] == 0.0 else p[Q_FMV * B + k]
                    w[(W_DX + X_VM) * B + k] = (F_h + F_m - p[Q_BM * B + k] * v_m - p[Q_KM * B + k] * x_m) * p[
                        Q_IMM * B + k]
                    w[W_FEXT * B + k] = F_ext
                    w[W_FHO * B + k] = F_h
                    w[W_FF * B + k] = F_f

    return rhs_lockstep


NO_SIMD_B = 8
#: the variants on the package's scalar code (array-of-structures inputs), by name
SCALAR = {"scalar": rhs_scalar, "scalar alternating": rhs_scalar_alternating, "scalar npy-err": rhs_scalar_numpy_errors,
          "interleaved 2": rhs_interleaved2, "interleaved 4": rhs_interleaved4}
#: the same on chained right-hand sides (each waits for its copy's previous one); they take a scratch ``XT``
CHAINED = {"chained": rhs_chained, "chained interl. 2": rhs_chained_interleaved2}
#: the lockstep variants (structure-of-arrays workspace), by name: (B, kernel)
LOCKSTEP = {f"lockstep {B}": (B, make_lockstep(B, True)) for B in BLOCKS}
LOCKSTEP[f"lockstep {NO_SIMD_B} noSIMD"] = (NO_SIMD_B, make_lockstep(NO_SIMD_B, False))
NUMPY_ERRORS = {"scalar npy-err"} | {n for n in LOCKSTEP if not n.endswith("noSIMD")}


# ---------------------------------------------------------------------------------------------------------------
# Running, checking, timing, counting
# ---------------------------------------------------------------------------------------------------------------


class Probe:
    """The inputs in both layouts and one runner per variant (``run(name, reps)``)."""

    def __init__(self, inp: dict[str, np.ndarray]) -> None:
        self.inp = inp
        self.n_rounds, self.n = inp["U"].shape
        self.m = self.n_rounds * self.n
        self.DX = np.zeros((self.n_rounds, self.n, NX))
        self.F = np.zeros((self.n_rounds, self.n, 3))
        self.soa = {B: soa_blocks(inp, B) for B in BLOCKS}
        self.XT = np.zeros((2, NX))
        self.names = list(SCALAR) + list(CHAINED) + list(LOCKSTEP)

    def run(self, name: str, reps: int) -> None:
        i = self.inp
        if name in SCALAR:
            SCALAR[name](i["X"], i["U"], i["FWD"], i["ROWS"], i["PAR"], i["SCEN"], self.DX, self.F, reps)
        elif name in CHAINED:
            CHAINED[name](i["X"], i["U"], i["FWD"], i["ROWS"], i["PAR"], i["SCEN"], self.DX, self.F, reps, self.XT)
        else:
            B, fn = LOCKSTEP[name]
            W, PB = self.soa[B]
            fn(W, PB, reps, B)

    def results(self, name: str) -> tuple[np.ndarray, np.ndarray]:
        """(dx, (F_ext, F_h, F_f)) of the last run of ``name``, per input (round, copy)."""
        if name in SCALAR or name in CHAINED:
            return self.DX.copy(), self.F.copy()
        B = LOCKSTEP[name][0]
        W = self.soa[B][0].reshape(self.n_rounds, self.n // B, N_W, B)
        dx = np.moveaxis(W[:, :, W_DX:W_DX + NX, :], 2, 3).reshape(self.n_rounds, self.n, NX)
        f = np.moveaxis(W[:, :, W_FEXT:W_FF + 1, :], 2, 3).reshape(self.n_rounds, self.n, 3)
        return dx, f

    def dispatcher(self, name: str) -> Any:
        return SCALAR[name] if name in SCALAR else CHAINED[name] if name in CHAINED else LOCKSTEP[name][1]


def bits_equal(a: np.ndarray, b: np.ndarray) -> bool:
    return bool(np.array_equal(np.ascontiguousarray(a).view(np.uint64), np.ascontiguousarray(b).view(np.uint64)))


def check_bits(probe: Probe) -> dict[str, bool]:
    """Every variant's dx/dt and forces against the scalar's, bit for bit, on every input."""
    probe.run("scalar", 1)
    ref_dx, ref_f = probe.results("scalar")
    out = {}
    for name in probe.names[1:]:
        probe.run(name, 1)
        dx, f = probe.results(name)
        out[name] = bits_equal(dx, ref_dx) and bits_equal(f, ref_f)
    return out


def asm_counts(dispatcher: Any, numpy_errors: bool) -> dict[str, int]:
    """Vector instructions in the compiled code: packed double multiplies and adds/subtracts, packed square roots,
    instructions naming a ymm or zmm register. numba does not keep the assembly of code loaded from its cache, so
    the function is compiled again here, uncached, with the same options and signature."""
    opts: dict[str, Any] = {"_nrt": False}
    if numpy_errors:
        opts["error_model"] = "numpy"
    fresh = njit(**opts)(dispatcher.py_func)
    asm = ""
    for sig in dispatcher.signatures:
        fresh.compile(sig)
        asm += fresh.inspect_asm(sig)
    lines = [ln.strip() for ln in asm.splitlines() if ln.startswith("\t") and not ln.strip().startswith(".")]
    return {
        "vmulpd": sum(ln.startswith("vmulpd") for ln in lines),
        "vaddpd/vsubpd": sum(ln.startswith(("vaddpd", "vsubpd")) for ln in lines),
        "vsqrtpd": sum(ln.startswith("vsqrtpd") for ln in lines),
        "ymm": sum("%ymm" in ln for ln in lines),
        "zmm": sum("%zmm" in ln for ln in lines),
        "instructions": len(lines),
    }


def asm_table(probe: Probe) -> dict[str, dict[str, int]]:
    """:func:`asm_counts` of every variant, kept in a file per version of this script, numba and host CPU (the
    recompilation takes a minute on a loaded machine)."""
    import hashlib

    import llvmlite.binding as llb
    import numba

    with open(__file__, "rb") as f:
        key = hashlib.sha256(f.read() + f"{numba.__version__} {llb.get_host_cpu_name()} "
                             f"{os.environ.get('NUMBA_CPU_NAME', '')}".encode()).hexdigest()[:16]
    path = os.path.join(HASWELL["NUMBA_CACHE_DIR"], f"asm-{key}.json")
    if os.path.exists(path):
        with open(path) as f:
            cached: dict[str, dict[str, int]] = json.load(f)
        if set(cached) == set(probe.names):
            return cached
    out = {n: asm_counts(probe.dispatcher(n), n in NUMPY_ERRORS) for n in probe.names}
    os.makedirs(os.path.dirname(path), exist_ok=True)
    with open(path, "w") as f:
        json.dump(out, f)
    return out


def time_variants(probe: Probe, rounds: int, target_s: float) -> dict[str, dict[str, float]]:
    """ns per copy-RHS in the calling thread: the best of ``rounds`` rounds (each about ``target_s``), with the
    median and the worst, the variants interleaved round by round so that load changes hit all alike."""
    reps = {}
    for name in probe.names:
        probe.run(name, 1)
        t0 = time.perf_counter()
        probe.run(name, 10)
        per = (time.perf_counter() - t0) / 10
        reps[name] = max(1, int(target_s / max(per, 1e-9)))
    samples: dict[str, list[float]] = {name: [] for name in probe.names}
    for _ in range(rounds):
        for name in probe.names:
            t0 = time.perf_counter()
            probe.run(name, reps[name])
            samples[name].append((time.perf_counter() - t0) / (reps[name] * probe.m) * 1e9)
    return {name: {"best": min(s), "median": float(np.median(s)), "worst": max(s)} for name, s in samples.items()}


def piece_stats(counts: np.ndarray, blocks: tuple[int, ...]) -> dict[str, Any]:
    """The RK4 steps per period per copy (periods that integrated: a reset step integrates nothing) and, for
    blocks of B consecutive copies stepped together, the mean of the block's largest count over the mean count:
    what masked lanes (every lane running the block's worst number of pieces) cost in right-hand sides."""
    valid = counts > 0
    c = counts[valid]
    hist = {int(v): float(np.mean(c == v)) for v in np.unique(c)}
    out: dict[str, Any] = {"mean": float(c.mean()), "hist": hist, "periods": int(c.size)}
    for B in blocks:
        n = counts.shape[1] // B * B
        blk = counts[:, :n].reshape(counts.shape[0], n // B, B)
        ok = np.all(blk > 0, axis=2)  # blocks with a resetting copy left out
        worst = blk.max(axis=2)[ok]
        out[f"worst/mean {B}"] = float(worst.mean() / blk[ok].mean())
    return out


# ---------------------------------------------------------------------------------------------------------------
# The callgrind child
# ---------------------------------------------------------------------------------------------------------------


def callgrind(cmd: str) -> None:
    if os.environ.get("LOCKSTEP_CG"):
        subprocess.run(["callgrind_control", *cmd.split(), str(os.getpid())], capture_output=True, check=False)


def child(npz: str, reps: int, step_copies: int) -> None:
    """Run under callgrind (or natively, to fill the numba cache first): every variant at ``reps`` and ``2 reps``
    with collection on, a dump after each; then ``vector_step_serial`` at 10 and 20 steps of ``step_copies``."""
    data = np.load(npz)
    probe = Probe({k: data[k] for k in data.files})
    for name in probe.names:
        probe.run(name, 1)
        for r in (reps, 2 * reps):
            callgrind("-i on")
            probe.run(name, r)
            callgrind("-i off")
            callgrind(f"--dump={name.replace(' ', '_')}_{r}")
    import gymnasium as gym

    import pneutele_gym  # noqa: F401
    from pneutele_gym.envs.vector_env import vector_step_serial

    venv = gym.make_vec("PneumaticTeleop-v0", num_envs=step_copies, vectorization_mode="vector_entry_point")
    venv.reset(seed=0)
    venv.action_space.seed(0)
    for _ in range(50):
        venv.step(venv.action_space.sample())
    args = step_args(venv.unwrapped)
    vector_step_serial(*args)
    for r in (10, 20):
        callgrind("-i on")
        for _ in range(r):
            vector_step_serial(*args)
        callgrind("-i off")
        callgrind(f"--dump=step_{r}")


def read_dumps(base: str) -> dict[str, dict[str, int]]:
    """The totals of every dump file ``base.N`` (``callgrind_control --dump=LABEL``) by its label: instructions
    (Ir), conditional branches (Bc) and their mispredictions by callgrind's simulated predictor (Bcm), ..."""
    out = {}
    d = os.path.dirname(base)
    for fn in os.listdir(d):
        if not fn.startswith(os.path.basename(base) + "."):
            continue
        with open(os.path.join(d, fn)) as f:
            text = f.read()
        trig = re.search(r"^desc: Trigger: dump (\S+)$", text, re.M)
        events = re.search(r"^events: (.+)$", text, re.M)
        tot = re.search(r"^totals: ([\d ]+)$", text, re.M)
        if trig and tot and events:
            out[trig.group(1)] = dict(zip(events.group(1).split(), map(int, tot.group(1).split()), strict=True))
    return out


def count_instructions(probe: Probe, tmp: str, reps: int, step_copies: int) -> dict[str, dict[str, float]]:
    """Instructions (and conditional branches, simulated mispredictions) per copy-RHS of every variant and per
    copy-step of ``vector_step_serial`` (haswell code), from the difference of two callgrind counts (reps and
    2 reps), so that the calls' fixed cost drops out."""
    npz = os.path.join(tmp, "inputs.npz")
    savez: Any = np.savez
    savez(npz, **probe.inp)
    env = dict(os.environ, **HASWELL)
    cmd = [sys.executable, os.path.abspath(__file__), "--child", npz, "--reps", str(reps),
           "--step-copies", str(step_copies)]
    subprocess.run(cmd, env=env, check=True)  # fills the haswell cache: no compiling under valgrind
    base = os.path.join(tmp, "cg.out")
    subprocess.run(["valgrind", "--tool=callgrind", "--instr-atstart=no", "--branch-sim=yes",
                    f"--callgrind-out-file={base}", *cmd],
                   env=dict(env, LOCKSTEP_CG="1"), check=True, capture_output=True)
    if os.environ.get("LOCKSTEP_KEEP"):
        subprocess.run(["cp", "-r", tmp, os.environ["LOCKSTEP_KEEP"]], check=False)
    dumps = read_dumps(base)
    out: dict[str, dict[str, float]] = {}
    for name in probe.names:
        key = name.replace(" ", "_")
        hi, lo = dumps[f"{key}_{2 * reps}"], dumps[f"{key}_{reps}"]
        out[name] = {e: (hi[e] - lo[e]) / (reps * probe.m) for e in hi}
    hi, lo = dumps["step_20"], dumps["step_10"]
    out["copy-step"] = {e: (hi[e] - lo[e]) / (10 * step_copies) for e in hi}
    return out


# ---------------------------------------------------------------------------------------------------------------
# Report
# ---------------------------------------------------------------------------------------------------------------


def report(res: dict[str, Any]) -> str:
    """The table, the piece statistics and the conclusion."""
    names = res["names"]
    t, ir, asm, bits = res["time"], res.get("ir"), res["asm"], res["bits"]
    lines = [f"inputs: {res['m']} copy-RHS ({res['copies']} copies x {res['rounds']} sampled steps; instructions on "
             f"the first {res.get('ir_m', 0)}); numba SVML: {res['svml']} (exp, tanh: one libm call per lane)", "",
             "Ir: instructions per copy-RHS (callgrind, haswell code); Bcm: conditional branches mispredicted by "
             "callgrind's simulated predictor; ns: one thread, host code; asm: host code", ""]
    head = (f"{'variant':<20}{'Ir/RHS':>8}{'vs a':>7}{'Bcm':>6}{'ns best':>9}{'median':>8}{'worst':>8}{'vs a':>7}"
            f"  {'bit-equal':<10}{'vmulpd':>7}{'vadd/sub':>9}{'vsqrtpd':>8}{'ymm':>6}{'zmm':>6}")
    lines += [head, "-" * len(head)]
    for n in names:
        irs = f"{'-':>8}{'-':>7}{'-':>6}"
        if ir and n in ir:
            c = ir[n]
            irs = f"{c['Ir']:8.1f}{c['Ir'] / ir['scalar']['Ir']:7.3f}{c.get('Bcm', 0.0):6.1f}"
        a = asm[n]
        lines.append(f"{n:<20}{irs}{t[n]['best']:9.2f}{t[n]['median']:8.2f}{t[n]['worst']:8.2f}"
                     f"{t[n]['best'] / t['scalar']['best']:7.3f}  {('ref' if n == 'scalar' else str(bits[n])):<10}"
                     f"{a['vmulpd']:7d}{a['vaddpd/vsubpd']:9d}{a['vsqrtpd']:8d}{a['ymm']:6d}{a['zmm']:6d}")
    ps = res["pieces"]
    rhs = 4 * ps["mean"] + 1
    lines += ["", f"RK4 steps per period per copy ({ps['periods']} periods): mean {ps['mean']:.3f}; "
              + ", ".join(f"{k}: {100 * v:.2f} %" for k, v in ps["hist"].items()),
              "a block's largest count over the mean (masked lanes): "
              + ", ".join(f"B={B}: {ps[f'worst/mean {B}']:.3f}" for B in BLOCKS)]
    step = res["step_ns"]
    t_rhs, t_chain = rhs * t["scalar"]["best"], rhs * t["chained"]["best"]
    lines.append(f"copy-step (vector_step_serial, one thread): {min(step):.0f} ns best, {np.median(step):.0f} median; "
                 f"{rhs:.1f} RHS per step x {t['scalar']['best']:.1f} ns (independent) or {t['chained']['best']:.1f} "
                 f"ns (chained) = {100 * t_rhs / min(step):.0f} % or {100 * t_chain / min(step):.0f} % of it "
                 "(best times)")
    if ir:
        i_rhs, i_step = rhs * ir["scalar"]["Ir"], ir["copy-step"]["Ir"]
        lines.append(f"copy-step (vector_step_serial, haswell): {i_step:.0f} Ir; {rhs:.1f} RHS x "
                     f"{ir['scalar']['Ir']:.0f} = {i_rhs:.0f} Ir ({100 * i_rhs / i_step:.0f} %)")
    lines += ["", conclusion(res)]
    return "\n".join(lines)


def conclusion(res: dict[str, Any]) -> str:
    """One paragraph computed from the measurement."""
    t, ir, ps = res["time"], res.get("ir"), res["pieces"]

    def ratio(n: str) -> float:  # the measure given priority: instructions if counted, else best time
        return ir[n]["Ir"] / ir["scalar"]["Ir"] if ir else t[n]["best"] / t["scalar"]["best"]

    def tr(n: str) -> float:
        return t[n]["best"] / t["scalar"]["best"]

    measure = "instructions" if ir else "best time"
    parts = []
    for B in BLOCKS:
        n, wm = f"lockstep {B}", ps[f"worst/mean {B}"]
        parts.append(f"lockstep B={B}: {ratio(n):.2f} the scalar cost per copy-RHS in {measure} (time {tr(n):.2f}); "
                     f"with the block's worst piece count {ratio(n) * wm:.2f} (time {tr(n) * wm:.2f})")
    text = "; ".join(parts) + ". "
    il = [f"interleaved {K}" for K in INTERLEAVE]
    best_il = min(tr(n) for n in il)  # interleaving can only save time, not instructions
    verdict = "saves time" if best_il < 0.8 else "costs time" if best_il > 1.0 else "saves no more than the noise"
    text += (f"Interleaving the package's scalar code {verdict} (best times; the best of a variant's rounds varies "
             "by about 20 % from run to run here): "
             + ", ".join(f"{n} {ratio(n):.2f} ({measure}), time {tr(n):.2f}" for n in il))
    ns = f"lockstep {NO_SIMD_B} noSIMD"
    text += (f"; the lockstep code compiled without SIMD runs {ratio(ns):.2f} the scalar instructions in "
             f"{tr(ns):.2f} its time (it is branch-free). ")
    text += (f"Chained as the integrator's stages are (each right-hand side waiting for its copy's previous one), the "
             f"scalar code takes {tr('chained'):.2f} the time of independent calls, and two chains interleaved "
             f"{t['chained interl. 2']['best'] / t['chained']['best']:.2f} the time of one chain per copy-RHS. ")
    rhs = 4 * ps["mean"] + 1
    share_t = rhs * t["chained"]["best"] / min(res["step_ns"])
    best_b = min(BLOCKS, key=lambda B: ratio(f"lockstep {B}") * ps[f"worst/mean {B}"])
    g_mask = ratio(f"lockstep {best_b}") * ps[f"worst/mean {best_b}"]
    g_free = min(ratio(f"lockstep {B}") for B in BLOCKS)
    if ir:
        share = rhs * ir["scalar"]["Ir"] / ir["copy-step"]["Ir"]
        text += (f"The right-hand side is {100 * share:.0f} % of a copy-step's instructions "
                 f"({100 * share_t:.0f} % of its time, by the best chained time), so a whole step would go to "
                 f"{1.0 - share * (1.0 - g_mask):.2f} of today's instructions with masked lanes (B={best_b}) and to "
                 f"{1.0 - share * (1.0 - g_free):.2f} at best (no lane idle), everything else unchanged. ")
    else:
        text += (f"The right-hand side is about {100 * share_t:.0f} % of a copy-step's time, so a whole step would go "
                 f"to {1.0 - share_t * (1.0 - g_mask):.2f} of today's with masked lanes (B={best_b}). ")
    noise = max(v["worst"] / v["best"] for v in t.values())
    text += (f"Times were noisy (a variant's worst round up to {noise:.1f}x its best); every lockstep result "
             f"equals the scalar one bit for bit: {all(res['bits'].values())}.")
    return text


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--quick", action="store_true",
                    help="fewer copies, steps and rounds, and no instruction counts (under a minute)")
    ap.add_argument("--no-callgrind", action="store_true", help="times only, no instruction counts")
    ap.add_argument("--json", help="also write the results to this file")
    ap.add_argument("--child", help=argparse.SUPPRESS)
    ap.add_argument("--reps", type=int, default=4, help=argparse.SUPPRESS)
    ap.add_argument("--step-copies", type=int, default=128, help=argparse.SUPPRESS)
    a = ap.parse_args()
    if a.child:
        child(a.child, a.reps, a.step_copies)
        return
    import numba

    t_start = time.perf_counter()

    def log(what: str) -> None:
        print(f"[{time.perf_counter() - t_start:6.1f} s] {what}", file=sys.stderr, flush=True)

    copies, steps, rounds, timing_rounds, target = (256, 200, 8, 9, 0.01) if a.quick else (1024, 400, 8, 21, 0.02)
    log(f"stepping a vector env of {copies} copies for {steps} steps")
    inp = collect_inputs(copies, steps, rounds, seed=0)
    probe = Probe(inp)
    log("checking bits")
    res: dict[str, Any] = {"names": probe.names, "m": probe.m, "copies": copies, "rounds": rounds,
                           "svml": bool(getattr(numba.config, "USING_SVML", False))}
    res["bits"] = check_bits(probe)
    log("counting vector instructions")
    res["asm"] = asm_table(probe)
    log("timing")
    res["time"] = time_variants(probe, timing_rounds, target)
    res["pieces"] = piece_stats(inp["counts"], BLOCKS)
    res["step_ns"] = [float(v) for v in inp["step_ns"]]
    if not (a.no_callgrind or a.quick):
        log("counting instructions (a child compiled for haswell, then the same under callgrind)")
        with tempfile.TemporaryDirectory() as tmp:
            small = {k: v[:, :256] if k in ("X", "ROWS", "U", "FWD") else v[:256] for k, v in inp.items()
                     if k in ("X", "ROWS", "U", "FWD", "PAR", "SCEN")}
            sp = Probe(small)
            res["ir_m"] = sp.m
            res["ir"] = count_instructions(sp, tmp, 2, 128)
    log("done")
    print(report(res))
    if a.json:
        with open(a.json, "w") as f:
            json.dump(res, f, indent=1, default=str)


if __name__ == "__main__":
    # run as the module ``lockstep_probe`` (this directory is on sys.path), not as ``__main__``: numba's cache then
    # holds the compiled functions under one module name, whether this runs as a script or is imported by the tests
    import lockstep_probe

    lockstep_probe.main()
