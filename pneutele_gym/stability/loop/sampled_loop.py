"""The compiled tangent path of the sampled closed loop (the fast backend of ``closed_loop_spectrum``).

For each 2 ms sample, the nominal state ``s`` and ``m`` perturbed copies ``s + d_j`` are stepped *together* at
the same sample time by one compiled call (:mod:`pneutele_gym.stability.loop.loop_kernel`, built on the
environment's own step kernel). With ``tangent="directional"`` (the default) the perturbations lie along the
``m = k`` columns of the tangent frame (in units of ``state_scales()``): ``d_j = h scales * q_j``, and the
difference quotients ``(F(s + d_j) - F(s)) / h`` are the frame's next columns, so a sample costs ``k + 1`` steps,
not the ``n + 1`` of a full Jacobian. With ``tangent="jacobian"`` the ``n`` coordinate steps of the reference
path (:class:`pneutele_gym.stability.loop.closed_loop.EnvMap`) are taken and the frame is advanced by that
Jacobian exactly as the reference does; it reproduces the reference's numbers and serves to test this path.

The policy is evaluated once per sample on the batch of the ``m`` perturbed copies' observations
(``predict(obs_batch)``) and once on the nominal observation alone, as a rollout calls it (a float32 network may
round the last bit of a batched row differently; the nominal trajectory is then the policy's own rollout, bit for
bit). The paper's SMC (``SMCPolicy``, direct or as a zero residual) is evaluated inside the kernel, and then the whole
multi-sample loop runs compiled.

Kinks: a perturbed copy that ends on another side of one of the model's known non-differentiable points than the
nominal copy (see :func:`pneutele_gym.stability.loop.loop_kernel.side_bits`), or hits an end stop a different number of
times, straddled a kink. That direction is then re-taken backward (``s - d_j``); if the backward step straddles a
kink too, the central quotient of the two is used. The numbers of such samples and quotients are reported.

Supported environments: :class:`pneutele_gym.envs.PneumaticTeleopEnv` with an ideal loop (no sensors, estimator
or non-ideal channel) and a compiled scenario (no Python force functions); others use the reference path.
The copies keep their own clock, so the run may be longer than the environment's episode (the scenario's time
profiles are defined for all times).
"""

from __future__ import annotations

import copy
import math
from typing import Any

import numpy as np
import numpy.typing as npt

from pneutele_gym._indices import NX
from pneutele_gym.envs.kernel import new_buffers
from pneutele_gym.stability.core.errors import NonFiniteError
from pneutele_gym.stability.core.frames import qr_update
from pneutele_gym.stability.core.jacobians import gram_schmidt_inplace
from pneutele_gym.stability.loop import loop_kernel as lk
from pneutele_gym.stability.loop.options import TANGENTS, LoopOptions

FloatArray = npt.NDArray[np.float64]


def fast_path_reason(base: Any) -> str | None:
    """``None`` if the compiled path can run ``base`` (an unwrapped environment), else why it cannot."""
    from pneutele_gym.envs.teleop_env import PneumaticTeleopEnv

    if not isinstance(base, PneumaticTeleopEnv):
        return f"the environment is a {type(base).__name__}, not a PneumaticTeleopEnv"
    if base.realism is not None:
        return "sensors, an estimator or a non-ideal channel run in Python (not in the compiled step)"
    try:
        real = base.realization
    except RuntimeError:
        return "the environment has not been reset"
    if real.has_python_forces:
        return "the scenario has Python force functions (sampled in Python every step)"
    return None


def compiled_policy_code(policy: Any) -> int:
    """The kernel's code for a policy it evaluates itself, or :data:`loop_kernel.POLICY_GIVEN`."""
    from pneutele_gym.control import SMCPolicy

    if type(policy) is SMCPolicy:
        return lk.POLICY_SMC_DIRECT if policy.action_mode == "direct" else lk.POLICY_ZERO
    return lk.POLICY_GIVEN


def batch_actions(policy: Any, obs: np.ndarray, deterministic: bool) -> FloatArray:
    """``policy.predict`` on a batch of observations, as the environment applies the actions (float64, clipped to
    [-1, 1]); ValueError naming the policy if the shape is wrong or an action is not finite."""
    out = policy.predict(obs, deterministic=deterministic)
    act = out[0] if isinstance(out, tuple) else out
    arr = np.asarray(act, dtype=np.float64)
    b = obs.shape[0]
    if arr.size != b:
        raise ValueError(f"policy.predict on a batch of {b} observations returned actions of shape {arr.shape}; "
                         f"the evaluator needs one action per observation, shape ({b}, 1)")
    arr = arr.reshape(b)
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"policy.predict returned non-finite actions {arr.tolist()}")
    return np.clip(arr, -1.0, 1.0)


def single_action(policy: Any, obs: np.ndarray, deterministic: bool) -> float:
    """``policy.predict`` on one observation (shape (15,), as a rollout calls it), as the environment applies it."""
    out = policy.predict(obs, deterministic=deterministic)
    arr = np.asarray(out[0] if isinstance(out, tuple) else out, dtype=np.float64)
    if arr.size != 1:
        raise ValueError(f"policy.predict on one observation returned an action of shape {arr.shape}, not (1,)")
    a = float(arr.reshape(-1)[0])
    if not math.isfinite(a):
        raise ValueError(f"policy.predict returned a non-finite action {a!r}")
    return min(max(a, -1.0), 1.0)


class LoopCopies:
    """``m + 1`` copies of one environment's sampled loop and the scratch of the tangent kernels.

    Args:
        base: the unwrapped, reset environment (see :func:`fast_path_reason`).
        m: number of perturbed copies.
    """

    def __init__(self, base: Any, m: int) -> None:
        reason = fast_path_reason(base)
        if reason is not None:
            raise ValueError(f"the compiled closed-loop path cannot run this environment: {reason}")
        self.base = base
        self.m = m
        c = m + 1
        n = NX + 2
        self.n = n
        # the copies' buffers (one row each), the environment's records: its episode (plant, packed scenario,
        # intended position) and its step model, shared by every copy
        self.bufs = new_buffers(base.substeps, c)  # zero force samples: compiled scenarios only
        self.drive = base.drive
        self.model = base.model
        self.batch = lk.CopyBatch(self.bufs, self.drive, self.model)
        self.tan = lk.TangentScratch(
            S=np.zeros((c, n)), OUT=np.zeros((c, n)), FWD=np.zeros((c, n)), D=np.zeros((max(m, 1), n)),
            BITS=np.zeros((c, 3), dtype=np.int64), A=np.zeros(c), active=np.ones(c, dtype=np.bool_),
            flags=np.zeros(c, dtype=np.int64), back_ok=np.zeros(c, dtype=np.int64), norms=np.ones(max(m, 1)),
            W=np.zeros((n, max(m, 1))), gs_work=np.zeros(max(m, 1)),
        )
        # short names (the same arrays)
        self.OBS = self.bufs.obs
        t = self.tan
        self.S, self.OUT, self.FWD, self.D, self.A, self.active = t.S, t.OUT, t.FWD, t.D, t.A, t.active
        self.flags, self.back_ok = t.flags, t.back_ok
        self.dt = float(base.dt)

    # the two halves of a sample, for policies evaluated in Python
    def begin(self, k: int, frame: lk.Frame) -> bool:
        return bool(lk.begin_sample(k, frame, self.tan, self.batch))

    def end(self, k: int, guard: bool) -> tuple[int, int, int]:
        status, bad, n_bad = lk.end_sample(k, guard, self.tan, self.batch)
        return int(status), int(bad), int(n_bad)

    def begin_retry(self, k: int, frame: lk.Frame) -> None:
        lk.begin_retry(k, frame, self.tan, self.batch)

    def end_retry(self, k: int, counts: np.ndarray) -> tuple[int, int]:
        status, bad = lk.end_retry(k, counts, self.tan, self.batch)
        return int(status), int(bad)

    def prepare(self, k: int, S: FloatArray) -> None:
        """Load rows of ``S`` into the copies at sample ``k`` (observations in ``self.OBS``)."""
        self.active[:] = True
        lk.prepare_copies(k, S, self.active, self.batch)

    def step(self, k: int) -> tuple[int, int]:
        """Step every prepared copy with the actions in ``self.A`` (next states in ``self.OUT``)."""
        status, bad = lk.step_copies(k, self.A, self.active, self.batch, self.OUT, self.tan.BITS)
        return int(status), int(bad)


class TangentRunner:
    """The nominal trajectory and a k-column tangent frame of the sampled loop, advanced by the compiled path.

    Args:
        base: the unwrapped, reset environment; its present state and sample are the start.
        policy: anything with ``predict(obs_batch, deterministic=...)``; ``SMCPolicy`` runs compiled.
        k: number of exponents.
        q0: initial orthonormal frame (n x k); in units of ``scales`` for ``"directional"``, in raw coordinates
            for ``"jacobian"`` (as the reference path).
        scales: ``state_scales()``.
        fd_step: step relative to the scales (a scalar).
        opts: the run's validated options, of which the runner reads ``qr_interval`` (samples between
            re-orthonormalizations), ``tangent`` (``"directional"`` or ``"jacobian"``), ``kink_guard`` (re-take
            differences that straddle a kink, see the module docstring) and ``deterministic`` (passed to ``predict``).
    """

    def __init__(self, base: Any, policy: Any, k: int, q0: FloatArray, scales: FloatArray, fd_step: float,
                 opts: LoopOptions) -> None:
        # the run's validated options: the QR interval, the tangent method, the kink guard, deterministic actions
        qr_interval, tangent, kink_guard, deterministic = opts.qr_interval, opts.tangent, opts.kink_guard, \
            opts.deterministic
        if tangent not in TANGENTS:
            raise ValueError(f"tangent must be one of {TANGENTS}, got {tangent!r}")
        self.tangent = tangent
        self.n = NX + 2
        self.kk = k
        m = k if tangent == "directional" else self.n
        self.copies = LoopCopies(base, m)
        self.policy = policy
        self.code = compiled_policy_code(policy)
        self.deterministic = bool(deterministic)
        self.scales = np.ascontiguousarray(scales, dtype=np.float64)
        self.h = float(fd_step)
        self.qre = int(qr_interval)
        self.guard = bool(kink_guard)
        self.s = np.asarray(base.get_state(), dtype=np.float64).copy()
        self.k = int(round(base.time / base.dt))
        self.dt = float(base.dt)
        self.Q = np.ascontiguousarray(q0, dtype=np.float64).copy()
        self.eye = np.eye(self.n)
        self.phase = np.zeros(1, dtype=np.int64)
        self.counts = np.zeros(3, dtype=np.int64)  # kink samples, backward quotients, central quotients
        self.logdet = 0.0
        self.env_steps = 0
        self.names = tuple(getattr(base, "state_names", ())) or None

    @property
    def time(self) -> float:
        return self.k * self.dt

    def warm(self) -> None:
        """Compile (or load from numba's cache) the kernels a run calls, on a throwaway copy: nothing of this runner
        moves, so a wall budget started after it excludes compilation."""
        trial = copy.deepcopy(self, {id(self.policy): self.policy})  # the policy is shared, never copied
        logs = np.zeros(self.kk)
        try:
            trial.run(1, logs)
            trial.flush(logs)
        except (FloatingPointError, ValueError):
            pass  # the real run meets (and reports) the same failure

    def _fail(self, status: int, sample: int, copy: int) -> None:
        t = (self.k + sample) * self.dt
        if status == lk.STATUS_OUTSIDE:
            raise NonFiniteError("state", t, self.s, self.names) from FloatingPointError(
                f"copy {copy}: an observation left its bounds (the simulation has left the physical range)")
        raise NonFiniteError("tangent" if copy > 0 else "state", t, self.s, self.names)

    def run(self, n_samples: int, logs: FloatArray) -> None:
        """Advance ``n_samples`` samples; ``ln R_jj`` of each re-orthonormalization is added to ``logs``."""
        if n_samples <= 0:
            return
        if self.tangent == "directional" and self.code != lk.POLICY_GIVEN:
            c = self.copies
            retaken = int(self.counts[1] + self.counts[2])
            status, done, bad = lk.run_directional(
                self.code, self.k, n_samples, self.guard, self._frame(self.Q), lk.Tally(self.phase, logs, self.counts),
                c.tan, c.batch)
            self.env_steps += int(done) * (self.kk + 1) + int(self.counts[1] + self.counts[2]) - retaken
            if status != lk.STATUS_OK:
                self._fail(int(status), int(done), int(bad))
            self.k += n_samples
            return
        for _ in range(n_samples):
            self._one(logs)
            self.k += 1

    def _actions(self, rows: np.ndarray | None = None) -> None:
        c = self.copies
        if self.code != lk.POLICY_GIVEN:
            obs = c.OBS if rows is None else c.OBS[rows]
            u = obs[:, 13].astype(np.float64)
            act = np.clip(u, -1.0, 1.0) if self.code == lk.POLICY_SMC_DIRECT else np.zeros_like(u)
        elif rows is None:
            # the nominal row alone, as a rollout evaluates it (a float32 network may round a batched row's last
            # bit differently, and the nominal trajectory must be the policy's own rollout); the copies batched
            act = np.empty(c.m + 1)
            act[0] = single_action(self.policy, c.OBS[0].copy(), self.deterministic)
            act[1:] = batch_actions(self.policy, c.OBS[1:].copy(), self.deterministic)
        else:
            act = batch_actions(self.policy, c.OBS[rows], self.deterministic)
        if rows is None:
            c.A[:] = act
        else:
            c.A[rows] = act

    def _frame(self, Q: FloatArray) -> lk.Frame:
        """The kernels' record of the nominal state and the frame ``Q`` (the same arrays)."""
        return lk.Frame(self.s, Q, self.scales, self.h, self.qre)

    def _one(self, logs: FloatArray) -> None:
        c = self.copies
        jac = self.tangent == "jacobian"
        frame = self._frame(self.eye if jac else self.Q)
        if not c.begin(self.k, frame):
            self._fail(lk.STATUS_NONFINITE, 0, 1)
        self._actions()
        status, bad, n_bad = c.end(self.k, self.guard)
        self.env_steps += c.m + 1
        if status != lk.STATUS_OK:
            self._fail(status, 0, bad)
        if n_bad:
            self.counts[0] += 1
            c.begin_retry(self.k, frame)
            rows = np.flatnonzero(c.active)
            self._actions(rows)
            status, bad = c.end_retry(self.k, self.counts)
            self.env_steps += rows.size
            if status != lk.STATUS_OK:
                self._fail(status, 0, bad)
        if not jac:
            if not lk.finish_sample(frame, lk.Tally(self.phase, logs, self.counts), c.tan):
                self._fail(lk.STATUS_NONFINITE, 0, 0)
            return
        # the reference path's Jacobian (EnvMap.advance, forward scheme), column j re-taken on a kink
        x_next = c.FWD[0]
        hh = np.diagonal(c.D).copy()
        J = c.FWD[1:].T.copy()
        J -= x_next[:, None]
        fl = c.flags[1:] == 1
        if fl.any():
            back = fl & (c.back_ok[1:] == 1)
            cen = fl & ~back
            J[:, back] = x_next[:, None] - c.OUT[1:][back].T
            J[:, cen] = 0.5 * (c.FWD[1:][cen].T - c.OUT[1:][cen].T)
        J /= hh[None, :]
        if not (np.all(np.isfinite(J)) and np.all(np.isfinite(x_next))):
            self._fail(lk.STATUS_NONFINITE, 0, 0)
        self.s = x_next.copy()
        self.Q = J @ self.Q
        self.logdet += float(np.linalg.slogdet(J)[1])
        self.phase[0] += 1
        if self.phase[0] >= self.qre:
            self.phase[0] = 0
            self.Q = qr_update(self.Q, logs, allow_zero=True)

    def flush(self, logs: FloatArray) -> None:
        """Re-orthonormalize now if samples were taken since the last time (at the end of a record)."""
        if self.phase[0] == 0:
            return
        self.phase[0] = 0
        if self.tangent == "jacobian":
            self.Q = qr_update(self.Q, logs, allow_zero=True)
        elif not gram_schmidt_inplace(self.Q, logs, self.copies.tan.gs_work):
            self._fail(lk.STATUS_NONFINITE, 0, 0)


def log_norm_state(s: FloatArray, scales: FloatArray) -> float:
    """``ln ||s / scales||`` (floored at ln 1e-300)."""
    return math.log(max(float(np.linalg.norm(s / scales)), 1e-300))
