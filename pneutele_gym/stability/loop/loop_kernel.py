"""Compiled batch step of the sampled closed loop: several copies of one sample, stepped together.

The stability evaluator of the sampled loop (:mod:`pneutele_gym.stability.loop.sampled_loop`) applies the map
``s_k -> s_{k+1}`` (one environment step under a policy) to the nominal state and to a few perturbed copies of
it *at the same sample time*. These kernels do that for a batch of copies in one call, with the environment's
own compiled step: every copy runs :func:`pneutele_gym.envs.kernel.copy_refresh` (what ``set_state`` does) and
:func:`pneutele_gym.envs.kernel.copy_step` (what ``step`` does), so a copy follows, to the bit, the trajectory
the single environment computes from the same state, time and action.

State layout (as :meth:`pneutele_gym.envs.PneumaticTeleopEnv.get_state`): the ``NX`` plant entries, the integral
of the error [m s] and the last applied command [V about neutral].

Besides the step, the kernels record on which side of each known non-differentiable point of the model a copy
is at the start and at the end of its step (:func:`side_bits`): chamber pressure equal to supply or atmospheric
pressure (the orifice law), spool at zero (flow direction), slave velocity zero (LuGre's ``|v|``), spring
contact onset, the end stops, the sign and the saturation of the SMC command, and the clipping of the action
and of the applied command. A perturbed copy whose bits differ from the nominal copy's (or that hit an end stop
a different number of times) straddled a kink: its difference quotient is not a derivative.

The kernels take records (named tuples of arrays, which numba compiles like separate arguments):
:class:`CopyBatch`, the environment's copies (their buffers, one row per copy, and the shared episode and step
model); :class:`TangentScratch`, the arrays of one sample; :class:`Frame`, the nominal state and the tangent
frame being advanced; :class:`Tally`, what a run accumulates; :class:`TwinPair`, a trajectory and its twin.

Policies that the kernels evaluate themselves (:data:`POLICY_SMC_DIRECT`, :data:`POLICY_ZERO`) let the whole
multi-sample loop run compiled (:func:`run_directional`); any other policy is evaluated in Python between
:func:`prepare_copies` and :func:`step_copies`.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from pneutele_gym._indices import NX, OBS_USMC, P_L, X_P1, X_P2, X_VS, X_XM, X_XS, X_XV, P_P_a, P_P_s, P_u_max
from pneutele_gym.envs.kernel import SIG, CopyBuffers, Drive, StepModel, buffers_row, copy_refresh, copy_step
from pneutele_gym.physics.jit import compiled
from pneutele_gym.physics.loads import S_ONE_SIDED, S_X_C
from pneutele_gym.stability.core.jacobians import gram_schmidt_inplace

#: Python policy: the actions are given to :func:`step_copies`.
POLICY_GIVEN = 0
#: ``SMCPolicy("direct")``: the action is the observed SMC command (entry ``u_smc``), clipped to [-1, 1].
POLICY_SMC_DIRECT = 1
#: ``SMCPolicy("residual")``: a zero residual.
POLICY_ZERO = 2

_SIG_URAW = SIG["u_smc_raw"]
_SIG_HITS = SIG["stop_hits"]

#: Status codes of the kernels (0 = fine).
STATUS_OK = 0
STATUS_OUTSIDE = 1  # a copy's observation left its bounds (the environment raises FloatingPointError)
STATUS_NONFINITE = 2  # a state, a difference or the tangent frame became non-finite


class TangentScratch(NamedTuple):
    """The arrays of a batch of ``c = m + 1`` copies (row 0 the nominal state, rows 1.. the perturbed ones) that
    the tangent kernels fill, n = NX + 2 state entries."""

    S: np.ndarray  #: (c, n) states loaded into the copies
    OUT: np.ndarray  #: (c, n) their next states
    FWD: np.ndarray  #: (c, n) next states of the forward copies
    D: np.ndarray  #: (m, n) the representable perturbations
    BITS: np.ndarray  #: (c, 3) int64: kink sides at the start and the end of the step, stop hits
    A: np.ndarray  #: (c,) actions
    active: np.ndarray  #: (c,) bool: which copies step
    flags: np.ndarray  #: (c,) int64: perturbed copies that straddled a kink
    back_ok: np.ndarray  #: (c,) int64: backward copies that did not
    norms: np.ndarray  #: (m,) norms of the frame's columns
    W: np.ndarray  #: (n, m) the frame's next columns
    gs_work: np.ndarray  #: (m,) scratch of the re-orthonormalization


class CopyBatch(NamedTuple):
    """The copies of one environment that a batch kernel steps: all share its episode and its step model."""

    bufs: CopyBuffers  #: one row per copy (:func:`pneutele_gym.envs.kernel.new_buffers` with ``copies``)
    drive: Drive  #: the environment's episode (plant, packed scenario, intended position), one copy's
    model: StepModel  #: the environment's step model


class Frame(NamedTuple):
    """The nominal state and the tangent frame that the directional kernels advance in place."""

    s: np.ndarray  #: (n,) the nominal full state (layout: ``get_state``)
    Q: np.ndarray  #: (n, m) the frame, in units of ``scales``
    scales: np.ndarray  #: (n,) the state's scales (``state_scales()``)
    h: float  #: perturbation length, relative to ``scales``
    qr_interval: int  #: samples between re-orthonormalizations


class Tally(NamedTuple):
    """What a run of samples accumulates (all updated in place)."""

    phase: np.ndarray  #: (1,) int64: samples since the last re-orthonormalization (or twin renormalization)
    logs: np.ndarray  #: ln R_jj of the re-orthonormalizations, (m,) (twin: ln(d / d0), (1,))
    counts: np.ndarray  #: (3,) int64: kink samples, backward quotients, central quotients


class TwinPair(NamedTuple):
    """A nominal trajectory and its renormalized twin (:func:`run_twin`)."""

    s: np.ndarray  #: (n,) the nominal full state, advanced in place
    twin: np.ndarray  #: (n,) the twin's, advanced in place
    scales: np.ndarray  #: (n,) the state's scales
    d0: float  #: the separation the twin is put back to, in units of ``scales``
    renorm: int  #: samples between renormalizations


@compiled
def side_bits(x, ctl, sig, par, scen, a):
    """Bit mask: on which side of each known kink of the model a copy is (see the module docstring)."""
    P_s = par[P_P_s]
    P_a = par[P_P_a]
    umax = par[P_u_max]
    b = 0
    if P_s >= x[X_P1]:
        b |= 1
    if P_s >= x[X_P2]:
        b |= 2
    if x[X_P1] >= P_a:
        b |= 4
    if x[X_P2] >= P_a:
        b |= 8
    if x[X_XV] >= 0.0:
        b |= 16
    if x[X_VS] >= 0.0:
        b |= 32
    if scen[S_ONE_SIDED] != 0.0 and x[X_XS] > scen[S_X_C]:
        b |= 64
    if x[X_XS] <= 0.0:
        b |= 128
    if x[X_XS] >= par[P_L]:
        b |= 256
    u_raw = sig[_SIG_URAW]
    if u_raw >= 0.0:
        b |= 512
    if u_raw >= umax:
        b |= 1024
    if u_raw <= -umax:
        b |= 2048
    if ctl[2] >= umax:
        b |= 4096
    if ctl[2] <= -umax:
        b |= 8192
    if a >= 1.0:
        b |= 16384
    if a <= -1.0:
        b |= 32768
    return b


@compiled
def load_state(s, x, ctl):
    """Put the full state ``s`` into a copy's plant state and controller memory (as ``set_state``)."""
    for q in range(NX):
        x[q] = s[q]
    ctl[0] = s[NX]
    ctl[1] = x[X_XS] - x[X_XM]
    ctl[2] = s[NX + 1]


@compiled
def store_state(x, ctl, out):
    """The full state of a copy into ``out``."""
    for q in range(NX):
        out[q] = x[q]
    out[NX] = ctl[0]
    out[NX + 1] = ctl[2]


@compiled
def policy_action(code, obs):
    """The action of a compiled policy for one observation (float32 entries, as ``SMCPolicy.predict``)."""
    if code == POLICY_SMC_DIRECT:
        return min(max(np.float64(obs[OBS_USMC]), -1.0), 1.0)
    return 0.0


@compiled
def prepare_copies(k, S, active, batch):
    """Load state row ``S[i]`` (c, n) into copy ``i`` of ``batch`` (a :class:`CopyBatch`) at sample ``k`` and
    compute its signals and observation (``batch.bufs.obs[i]``), for every ``i`` where ``active[i]`` (c,)."""
    bufs = batch.bufs
    for i in range(S.shape[0]):
        if active[i]:
            load_state(S[i], bufs.x[i], bufs.ctl[i])
            copy_refresh(k, buffers_row(bufs, i), batch.drive, batch.model)


@compiled
def step_copies(k, A, active, batch, OUT, BITS):
    """Step every active copy of ``batch`` (prepared by :func:`prepare_copies`) with action ``A[i]`` from sample
    ``k``.

    ``OUT[i]`` (c, n) receives the copy's next full state, ``BITS[i] = (side bits at the start, at the end, stop
    hits)``.
    Returns a status code (:data:`STATUS_OUTSIDE` if an observation left its bounds) and the first bad copy.
    """
    status = STATUS_OK
    bad = -1
    bufs = batch.bufs
    drive = batch.drive
    model = batch.model
    par = drive.par
    scen = drive.scen
    for i in range(A.shape[0]):
        if not active[i]:
            continue
        a = A[i]
        buf = buffers_row(bufs, i)
        BITS[i, 0] = side_bits(buf.x, buf.ctl, buf.sig, par, scen, a)
        _, inside = copy_step(a, k, buf, drive, model)
        BITS[i, 1] = side_bits(buf.x, buf.ctl, buf.sig, par, scen, a)
        BITS[i, 2] = int(buf.sig[_SIG_HITS])
        store_state(buf.x, buf.ctl, OUT[i])
        if not inside and status == STATUS_OK:
            status = STATUS_OUTSIDE
            bad = i
    return status, bad


@compiled
def perturb_rows(frame, sign, S, active, D):
    """Rows ``S[j + 1] = s + sign * D[j]`` for the active rows ``j + 1``, with ``D[j]`` the representable step
    along the unit direction ``Q[:, j]`` (in units of ``scales``) of length ``h``: ``(s + h scales q) - s``
    (``s``, ``Q``, ``scales``, ``h`` from the :class:`Frame`; ``D[j]`` is computed for ``sign > 0`` and reused
    for ``sign < 0``)."""
    s = frame.s
    Q = frame.Q
    scales = frame.scales
    h = frame.h
    m = Q.shape[1]
    n = s.shape[0]
    for j in range(m):
        if not active[j + 1]:
            continue
        if sign > 0.0:
            for q in range(n):
                D[j, q] = (s[q] + h * scales[q] * Q[q, j]) - s[q]
        for q in range(n):
            S[j + 1, q] = s[q] + sign * D[j, q]


@compiled
def kink_flags(BITS, active, flags):
    """``flags[i] = 1`` for each active perturbed row whose kink sides or stop hits differ from the nominal row's;
    returns the number of such rows."""
    n_bad = 0
    for i in range(1, BITS.shape[0]):
        f = 0
        if active[i]:
            if BITS[i, 0] != BITS[0, 0] or BITS[i, 1] != BITS[0, 1] or BITS[i, 2] != BITS[0, 2]:
                f = 1
                n_bad += 1
        flags[i] = f
    return n_bad


@compiled
def directional_update(frame, tan):
    """Difference quotients along the frame into ``tan.W``: ``W[:, j] = norms[j] (F(s + d_j) - F(s)) / (h scales)``
    (forward, ``F(s)`` in ``tan.FWD[0]``, ``F(s + d_j)`` in ``tan.FWD[j + 1]``), from the backward copy
    ``(F(s) - F(s - d_j))`` (``tan.OUT``) where ``flags[j + 1]`` and ``back_ok[j + 1]``, or central
    ``(F(s + d_j) - F(s - d_j)) / 2`` where the backward step straddled a kink too (``Q``, ``scales``, ``h`` from
    the :class:`Frame`, the rest from the :class:`TangentScratch`). Returns False on a non-finite quotient."""
    Q = frame.Q
    scales = frame.scales
    h = frame.h
    FWD = tan.FWD
    OUT = tan.OUT
    flags = tan.flags
    back_ok = tan.back_ok
    norms = tan.norms
    W = tan.W
    S_nom_next = FWD[0]
    n, m = Q.shape
    for j in range(m):
        for q in range(n):
            if flags[j + 1] == 0:
                d = FWD[j + 1, q] - S_nom_next[q]
            elif back_ok[j + 1] == 1:
                d = S_nom_next[q] - OUT[j + 1, q]
            else:
                d = 0.5 * (FWD[j + 1, q] - OUT[j + 1, q])
            w = norms[j] * d / (h * scales[q])
            if not math.isfinite(w):
                return False
            W[q, j] = w
    return True


@compiled
def begin_sample(k, frame, tan, batch):
    """First half of a tangent sample at sample ``k``: unit directions from the frame ``frame.Q`` (normalized in
    place, their norms into ``tan.norms``), the nominal state and the forward copies ``s + d_j`` into ``tan.S``,
    every copy of ``batch`` prepared (observations in ``batch.bufs.obs``). Returns False if a column of the
    frame is zero or non-finite."""
    s = frame.s
    Q = frame.Q
    norms = tan.norms
    S = tan.S
    active = tan.active
    n, m = Q.shape
    for j in range(m):
        nrm = 0.0
        for q in range(n):
            nrm += Q[q, j] * Q[q, j]
        nrm = math.sqrt(nrm)
        if not (math.isfinite(nrm) and nrm > 0.0):
            return False
        norms[j] = nrm
        for q in range(n):
            Q[q, j] /= nrm
    for i in range(m + 1):
        active[i] = True
    for q in range(n):
        S[0, q] = s[q]
    perturb_rows(frame, 1.0, S, active, tan.D)
    prepare_copies(k, S, active, batch)
    return True


@compiled
def end_sample(k, guard, tan, batch):
    """Second half: step every copy of ``batch`` with its action ``tan.A[i]``; the next states into ``tan.FWD``;
    with ``guard``, flag the copies that straddled a kink. Returns (status, bad copy, number flagged)."""
    OUT = tan.OUT
    FWD = tan.FWD
    flags = tan.flags
    status, bad = step_copies(k, tan.A, tan.active, batch, OUT, tan.BITS)
    for i in range(OUT.shape[0]):
        for q in range(OUT.shape[1]):
            FWD[i, q] = OUT[i, q]
    if guard:
        n_bad = kink_flags(tan.BITS, tan.active, flags)
    else:
        n_bad = 0
        for i in range(flags.shape[0]):
            flags[i] = 0
    return status, bad, n_bad


@compiled
def begin_retry(k, frame, tan, batch):
    """The backward copies ``s - d_j`` of the flagged directions, prepared (only those rows are active)."""
    active = tan.active
    active[0] = False
    for i in range(1, active.shape[0]):
        active[i] = tan.flags[i] == 1
    perturb_rows(frame, -1.0, tan.S, active, tan.D)
    prepare_copies(k, tan.S, active, batch)


@compiled
def end_retry(k, counts, tan, batch):
    """Step the backward copies; ``back_ok[i] = 1`` where the backward step stayed on the nominal copy's side of
    every kink (row 0 of ``BITS``, not stepped again); ``counts[1]`` / ``counts[2]`` count backward / central
    quotients."""
    active = tan.active
    back_ok = tan.back_ok
    BITS = tan.BITS
    status, bad = step_copies(k, tan.A, active, batch, tan.OUT, BITS)
    for i in range(1, active.shape[0]):
        back_ok[i] = 0
        if active[i]:
            if BITS[i, 0] == BITS[0, 0] and BITS[i, 1] == BITS[0, 1] and BITS[i, 2] == BITS[0, 2]:
                back_ok[i] = 1
                counts[1] += 1
            else:
                counts[2] += 1
    return status, bad


@compiled
def finish_sample(frame, tally, tan):
    """Difference quotients into the frame, the nominal state advanced, and every ``frame.qr_interval`` samples
    (counted by ``tally.phase[0]``) the frame re-orthonormalized (``ln R_jj`` added to ``tally.logs``). Returns
    False on a non-finite value."""
    s = frame.s
    Q = frame.Q
    phase = tally.phase
    FWD = tan.FWD
    W = tan.W
    n, m = Q.shape
    if not directional_update(frame, tan):
        return False
    for q in range(n):
        s[q] = FWD[0, q]
        if not math.isfinite(s[q]):
            return False
    for j in range(m):
        for q in range(n):
            Q[q, j] = W[q, j]
    phase[0] += 1
    if phase[0] >= frame.qr_interval:
        phase[0] = 0
        if not gram_schmidt_inplace(Q, tally.logs, tan.gs_work):
            return False
    return True


@compiled
def run_directional(code, k0, n_samples, guard, frame, tally, tan, batch):
    """``n_samples`` tangent samples with a compiled policy (``code``) from sample ``k0``: :func:`begin_sample`,
    :func:`end_sample`, on a kink (with ``guard``) :func:`begin_retry` / :func:`end_retry`, then
    :func:`finish_sample`.

    ``frame.s`` (the nominal state) and ``frame.Q`` (n x m frame in units of ``frame.scales``) are advanced in
    place; ``tally.phase[0]`` counts samples since the last re-orthonormalization; ``tally.counts`` accumulates
    (kink samples, backward quotients, central quotients). Returns ``(status, samples done, copy)``.
    """
    m = frame.Q.shape[1]
    counts = tally.counts
    A = tan.A
    active = tan.active
    OBS = batch.bufs.obs
    for it in range(n_samples):
        k = k0 + it
        if not begin_sample(k, frame, tan, batch):
            return STATUS_NONFINITE, it, 0
        for i in range(m + 1):
            A[i] = policy_action(code, OBS[i])
        status, bad, n_bad = end_sample(k, guard, tan, batch)
        if status != STATUS_OK:
            return status, it, bad
        if n_bad > 0:
            counts[0] += 1
            begin_retry(k, frame, tan, batch)
            for i in range(1, m + 1):
                if active[i]:
                    A[i] = policy_action(code, OBS[i])
            status, bad = end_retry(k, counts, tan, batch)
            if status != STATUS_OK:
                return status, it, bad
        if not finish_sample(frame, tally, tan):
            return STATUS_NONFINITE, it, 0
    return STATUS_OK, n_samples, -1


@compiled
def run_twin(code, k0, n_samples, pair, tally, tan, batch):
    """``n_samples`` samples from ``k0`` of a nominal trajectory ``pair.s`` and its twin ``pair.twin`` (a
    :class:`TwinPair`, advanced in place) under a compiled policy (``code``), the two as copies 0 and 1 of
    ``batch``.

    Every ``pair.renorm`` samples (counted by ``tally.phase[0]``) the separation ``d = ||(twin - s) / scales||``
    is measured, ``ln(d / d0)`` added to ``tally.logs[0]`` and the twin put back at distance ``d0`` along the
    separation (``tally.counts`` is not used). Returns ``(status, sample index, copy)``.
    """
    s = pair.s
    twin = pair.twin
    phase = tally.phase
    n = s.shape[0]
    S = tan.S
    OUT = tan.OUT
    A = tan.A
    active = tan.active
    OBS = batch.bufs.obs
    active[0] = True
    active[1] = True
    for it in range(n_samples):
        k = k0 + it
        for q in range(n):
            S[0, q] = s[q]
            S[1, q] = twin[q]
        prepare_copies(k, S, active, batch)
        A[0] = policy_action(code, OBS[0])
        A[1] = policy_action(code, OBS[1])
        status, bad = step_copies(k, A, active, batch, OUT, tan.BITS)
        if status != STATUS_OK:
            return status, it, bad
        for q in range(n):
            s[q] = OUT[0, q]
            twin[q] = OUT[1, q]
        phase[0] += 1
        if phase[0] >= pair.renorm:
            phase[0] = 0
            if not renormalize_twin(s, twin, pair.scales, pair.d0, tally.logs):
                return STATUS_NONFINITE, it, 1
    return STATUS_OK, n_samples, -1


@compiled
def renormalize_twin(s, twin, scales, d0, logs):
    """Add ``ln(d / d0)`` to ``logs[0]`` and put ``twin`` back at scaled distance ``d0`` from ``s``.

    A twin that coincides with the nominal state (the separation was lost in rounding) adds ``-inf``; the twin
    is then restarted along the first coordinate. Returns False on a non-finite separation."""
    n = s.shape[0]
    d2 = 0.0
    for q in range(n):
        r = (twin[q] - s[q]) / scales[q]
        d2 += r * r
    d = math.sqrt(d2)
    if not math.isfinite(d):
        return False
    if d == 0.0:
        logs[0] += -math.inf
        for q in range(n):
            twin[q] = s[q]
        twin[0] = s[0] + d0 * scales[0]
        return True
    logs[0] += math.log(d / d0)
    f = d0 / d
    for q in range(n):
        twin[q] = s[q] + (twin[q] - s[q]) * f
    return True


__all__ = [
    "TangentScratch", "CopyBatch", "Frame", "Tally", "TwinPair",
    "POLICY_GIVEN", "POLICY_SMC_DIRECT", "POLICY_ZERO", "STATUS_OK", "STATUS_OUTSIDE",
    "STATUS_NONFINITE", "side_bits", "prepare_copies", "step_copies", "perturb_rows", "kink_flags",
    "directional_update", "run_directional", "run_twin", "renormalize_twin",
]
