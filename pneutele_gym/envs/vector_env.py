"""``PneumaticTeleop-v0`` natively vectorized: N copies stepped by one parallel compiled kernel.

``gym.make_vec("PneumaticTeleop-v0", num_envs=N, vectorization_mode="vector_entry_point")`` builds a
:class:`PneumaticTeleopVectorEnv`. Every copy runs :func:`pneutele_gym.envs.kernel.copy_step`, the kernel the
single environment runs, inside one ``numba.prange`` loop over copies, so N copies give the same trajectories as
N single environments seeded ``seed, seed + 1, ..., seed + N - 1`` (gymnasium's ``SyncVectorEnv`` convention).
"""

from __future__ import annotations

import math
import threading
import time
from typing import Any, NamedTuple

import numpy as np
from gymnasium import error as gym_error
from gymnasium import spaces
from gymnasium.utils import seeding
from gymnasium.vector import AutoresetMode, VectorEnv
from numba import prange

from pneutele_gym._indices import INFO_STOPHITS, N_INFO, X_P1, X_P2, X_XM, X_XS
from pneutele_gym.envs.config import TeleopConfig, make_config
from pneutele_gym.envs.kernel import (
    INFO_NAMES,
    CopyBuffers,
    Drive,
    buffers_row,
    copy_refresh,
    copy_step,
    drive_row,
    new_buffers,
)
from pneutele_gym.envs.observation import OBS_NAMES
from pneutele_gym.envs.teleop_env import PneumaticTeleopEnv, check_action_array, pack_intended, sample_python_forces
from pneutele_gym.physics.jit import compiled, compiled_entry, parallel_compiled
from pneutele_gym.scenarios.scenario import Realization

#: Below this many stepping copies the serial kernel is used (starting the threads costs more than it saves).
PARALLEL_MIN_COPIES = 8
#: With ``threads="auto"``, each kernel is timed for its first ``_FIRST_CALLS`` calls; then the one that took less
#: wall time per copy (median of its last ``_TIMED`` calls) runs, and the other one runs again once every
#: ``_PROBE_EVERY`` calls to follow the machine's load.
_FIRST_CALLS = 3
_TIMED = 8
_PROBE_EVERY = 128
THREAD_MODES = ("auto", True, False)

# The threading layer is numba's default choice (tbb if installed, else OpenMP, else workqueue) or the user's
# (``NUMBA_THREADING_LAYER``): this package never sets it. numba fixes the layer for the whole process at its first
# parallel launch, so a library that chose one would choose it for its user's own parallel code too (a choice of
# workqueue once torch was imported made two user threads running their own ``parallel=True`` functions abort the
# interpreter). What the layers cost here is in docs/performance.md ("The vector env's threads").
#: numba's workqueue threading layer (the user's choice, or numba's when neither tbb nor OpenMP loads) aborts the
#: process when two Python threads enter a parallel region at once ("Concurrent access"); every parallel launch of
#: this module holds this lock, so two threads stepping vector envs take turns in the parallel kernel instead (each
#: launch already uses every core).
_PARALLEL_LOCK = threading.Lock()
_MASK_NAMES = tuple("_" + name for name in INFO_NAMES)


@compiled(inline=True)
def step_one(i, active, actions, ks, bufs, drives, model, out):
    """Step copy ``i`` of a batch from sample ``ks[i]`` to the next one if ``active[i]``: ``out.reward[i]`` gets its
    reward, ``out.inside[i]`` its bounds check and ``out.physical[i]`` its guard against an unphysical state (both
    chamber pressures above 0 and a finite reward); both flags are True for a copy that does not step. The body of
    :func:`vector_step` and :func:`vector_step_serial`."""
    if active[i]:
        buf = buffers_row(bufs, i)
        reward, inside = copy_step(actions[i], ks[i], buf, drive_row(drives, i), model)
        ks[i] += 1
        out.reward[i] = reward
        out.inside[i] = inside
        out.physical[i] = buf.x[X_P1] > 0.0 and buf.x[X_P2] > 0.0 and math.isfinite(reward)
    else:
        out.inside[i] = True
        out.physical[i] = True


#: Copies per call of :func:`step_block` in the parallel kernel (its threads share the blocks).
STEP_BLOCK = 8


@compiled
def step_block(b, active, actions, ks, bufs, drives, model, out):
    """:func:`step_one` for the copies ``b STEP_BLOCK`` up to ``(b + 1) STEP_BLOCK`` (or the last copy).

    The parallel kernel's loop runs over blocks and calls this, which is not inlined: inlined into the body of a
    ``numba.prange`` loop, the step was miscompiled (a copy's reward came out 0.0), and a call that is not inlined
    passes every array of the records by value, so one call per block of copies costs less than one per copy.
    """
    lo = b * STEP_BLOCK
    for i in range(lo, min(lo + STEP_BLOCK, actions.shape[0])):
        step_one(i, active, actions, ks, bufs, drives, model, out)


@parallel_compiled
def vector_step(active, actions, ks, bufs, drives, model, out):
    """:func:`pneutele_gym.envs.kernel.copy_step` for every copy where ``active`` is true, in parallel threads.

    ``bufs`` (:class:`~pneutele_gym.envs.kernel.CopyBuffers`) and ``drives`` (:class:`~pneutele_gym.envs.kernel.
    Drive`) hold one row per copy (the single environment's arrays stacked; ``drives.par`` is each copy's plant),
    ``model`` is the copies' common :class:`~pneutele_gym.envs.kernel.StepModel`; ``out`` (:class:`StepOutput`)
    receives the reward, the bounds check and the physical-state guard of each copy (:func:`step_one`), and
    ``ks`` (each copy's sample) advances by one for the stepped copies.
    """
    for b in prange((actions.shape[0] + STEP_BLOCK - 1) // STEP_BLOCK):
        # prange's index is unsigned: as int64, step_block has the serial kernel's signature (compiled once)
        step_block(np.int64(b), active, actions, ks, bufs, drives, model, out)


@compiled
def vector_step_serial(active, actions, ks, bufs, drives, model, out):
    """:func:`vector_step` in the calling thread (for a few copies, where starting threads costs more): the same
    :func:`step_block` calls, so the step is compiled once for both."""
    for b in range((actions.shape[0] + STEP_BLOCK - 1) // STEP_BLOCK):
        step_block(b, active, actions, ks, bufs, drives, model, out)


@compiled
def take_actions(arr, active, out):  # pragma: no cover (compiled)
    """``out`` gets ``arr`` clipped to [-1, 1]; returns True if the action of every copy where ``active`` is true is
    finite (``out`` then holds what the step applies)."""
    finite = True
    for i in range(arr.shape[0]):
        a = arr[i]
        if active[i] and not math.isfinite(a):
            finite = False
        out[i] = min(max(a, -1.0), 1.0)
    return finite


@compiled
def vector_refresh(mask, ks, bufs, drives, model):
    """:func:`pneutele_gym.envs.kernel.copy_refresh` for the copies where ``mask`` is true (after a reset)."""
    for i in range(ks.shape[0]):
        if mask[i]:
            copy_refresh(ks[i], buffers_row(bufs, i), drive_row(drives, i), model)


@compiled
def _scatter_rows(table, rows, flat, lengths):  # pragma: no cover (compiled)
    """Row ``rows[j]`` of ``table`` gets the ``lengths[j]`` values of ``flat`` that follow those of the rows before,
    zero-padded to the table's width."""
    o = 0
    for j in range(rows.shape[0]):
        row = table[rows[j]]
        n = lengths[j]
        for c in range(n):
            row[c] = flat[o + c]
        for c in range(n, row.shape[0]):
            row[c] = 0.0
        o += n


# numpy's SeedSequence (its default pool of 4 words, no spawn key) and PCG64 seeding, for reseeding a copy's
# generator in place: the state PCG64(SeedSequence(seed)) starts from, which a new generator costs 3x as much to get
# (tests/envs/test_vector_env.py compares the states with numpy's for seeds of 1 to 5 words)
_M32 = np.uint64(0xFFFFFFFF)
_INIT_A, _MULT_A = np.uint64(0x43B0D7E5), np.uint64(0x931E8875)
_INIT_B, _MULT_B = np.uint64(0x8B51F9DD), np.uint64(0x58F38DED)
_MIX_L, _MIX_R = np.uint64(0xCA01F9DD), np.uint64(0x4973F715)
_SHIFT = np.uint64(16)
_PCG_MULT = 0x2360ED051FC65DA44385DF649FCCF645
_MASK128 = (1 << 128) - 1


@compiled
def _seed_words(entropy, pool, out):  # pragma: no cover (compiled)
    """``out`` (8 words): ``SeedSequence(entropy).generate_state(4, np.uint64)`` as 32-bit words, for the 32-bit
    words ``entropy`` (uint64 array, least significant first); ``pool`` (4 words) is scratch."""
    n = entropy.shape[0]
    h = _INIT_A
    for i in range(4):
        v = entropy[i] if i < n else np.uint64(0)
        v = v ^ h
        h = (h * _MULT_A) & _M32
        v = (v * h) & _M32
        pool[i] = v ^ (v >> _SHIFT)
    for src in range(4):
        for dst in range(4):
            if src != dst:
                v = pool[src] ^ h
                h = (h * _MULT_A) & _M32
                v = (v * h) & _M32
                v = v ^ (v >> _SHIFT)
                r = (_MIX_L * pool[dst] - _MIX_R * v) & _M32
                pool[dst] = r ^ (r >> _SHIFT)
    for src in range(4, n):
        for dst in range(4):
            v = entropy[src] ^ h
            h = (h * _MULT_A) & _M32
            v = (v * h) & _M32
            v = v ^ (v >> _SHIFT)
            r = (_MIX_L * pool[dst] - _MIX_R * v) & _M32
            pool[dst] = r ^ (r >> _SHIFT)
    h = _INIT_B
    for i in range(8):
        v = pool[i % 4] ^ h
        h = (h * _MULT_B) & _M32
        v = (v * h) & _M32
        out[i] = v ^ (v >> _SHIFT)


class SeedError(gym_error.Error, ValueError):
    """A negative seed: refused as by the single environment (gymnasium's ``seeding.np_random`` raises
    ``gymnasium.error.Error``) and by numpy (``np.random.SeedSequence`` raises ``ValueError``); catchable as
    either."""


def pcg64_seed_state(seed: int, scratch: np.ndarray | None = None) -> dict[str, Any]:
    """The ``bit_generator.state`` of ``np.random.PCG64(np.random.SeedSequence(seed))`` for an int ``seed >= 0``
    (what ``gymnasium.utils.seeding.np_random(seed)`` starts from); :class:`SeedError` for a negative one."""
    if seed < 0:  # its 32-bit words would never end (n >>= 32 stays -1)
        raise SeedError(f"seed must be >= 0, got {seed}")
    words = []
    n = seed
    while True:
        words.append(n & 0xFFFFFFFF)
        n >>= 32
        if n == 0:
            break
    buf = np.empty(12, dtype=np.uint64) if scratch is None else scratch
    _seed_words(np.array(words, dtype=np.uint64), buf[:4], buf[4:])
    w = buf[4:].tolist()
    # the 32-bit words as 64-bit ones (little-endian pairs), then pairs of those (high, low) as 128-bit numbers
    initstate = (w[1] << 96) | (w[0] << 64) | (w[3] << 32) | w[2]
    initseq = (w[5] << 96) | (w[4] << 64) | (w[7] << 32) | w[6]
    inc = ((initseq << 1) | 1) & _MASK128
    state = inc  # pcg_setseq_128_srandom_r: state 0, one step, add initstate, one step
    state = (state + initstate) & _MASK128
    state = (state * _PCG_MULT + inc) & _MASK128
    return {"bit_generator": "PCG64", "state": {"state": state, "inc": inc}, "has_uint32": 0, "uinteger": 0}


class StepOutput(NamedTuple):
    """Per-copy results of a vector step."""

    reward: np.ndarray  #: (N,) float64
    inside: np.ndarray  #: (N,) bool: the copy's observation lies inside its bounds
    physical: np.ndarray  #: (N,) bool: both chamber pressures of the copy are above 0 and its reward is finite


class PneumaticTeleopVectorEnv(VectorEnv):
    """
    ## Description

    ``num_envs`` independent copies of :class:`pneutele_gym.envs.PneumaticTeleopEnv` (same model, scenarios,
    operators, rewards, observation and info), stepped together by one compiled kernel that runs the copies in
    parallel threads (``numba.prange``; the thread count is numba's, ``NUMBA_NUM_THREADS``). Each copy executes
    the single environment's own step kernel, so copy ``i`` reset with seed ``s + i`` follows exactly the
    trajectory of a single environment reset with that seed and given the same actions.

    ## Action Space

    ``Box(-1, 1, (num_envs, 1), float32)``, each row as in the single environment. An array of shape
    ``(num_envs, 1)`` or ``(num_envs,)`` of real numbers (float or integer dtype; strings, bools, complex and
    datetime values raise ``TypeError``); actions outside [-1, 1] are clipped; a wrong shape, or a NaN or infinite
    action for a copy that steps, raises ``ValueError`` naming the copies.

    ## Observation Space

    ``Box(-bound, bound, (num_envs, 15), float32)``, one row per copy, as in the single environment.

    ## Rewards, Starting State, Episode End

    As in the single environment, per copy. Copies are never terminated; each is truncated after
    ``episode_seconds``.

    ## Autoreset

    ``metadata["autoreset_mode"] = AutoresetMode.NEXT_STEP`` (gymnasium 1.x's default, as ``SyncVectorEnv``): the
    step after a copy's episode ended resets that copy instead of stepping it, ignoring its action, and returns
    its first observation, reward 0, ``terminated = truncated = False`` and its reset info. ``reset(options=
    {"reset_mask": mask})`` resets only the copies where ``mask`` is true (entries of the other copies in the
    returned info keep their present values; the ``_key`` masks say which copies were reset).

    ## Seeding

    ``reset(seed=s)`` seeds copy ``i`` with ``s + i``; a list seeds each copy (entries None or non-negative ints;
    floats, strings and bools raise ``TypeError``); ``None`` keeps each copy's generator
    (a fresh random one the first time). Autoresets continue each copy's generator, as a single environment does.

    ## Info

    A dict of arrays over copies, gymnasium's vector convention: for every key of the single environment's info
    (``t, x_m, ..., x_d, stop_hits``) an array of shape ``(num_envs,)``, and a boolean mask ``_key``.

    ## Scenarios with Python force functions

    Scenarios whose forces are Python callables (``FunctionOperator``, ``FunctionForce``) are supported: before
    each step their functions are sampled in Python at the RK4 stage times, exactly as the single environment
    does, and the copies are then stepped in the kernel with the others. This costs a Python call per such copy
    and step, so vectorizing them gains little.

    ## Threads

    ``threads="auto"`` (the default): with eight or more stepping copies, each step runs either in numba's threads
    (``NUMBA_NUM_THREADS``, one per core by default) or in the calling thread, whichever took less wall time per
    copy over its last 8 steps; the other way is timed again for 1 step out of every 128, so the choice follows the
    machine's load (on a machine whose cores are busy with other work, the threads wait for a core and the calling
    thread alone is faster). Both run the same compiled step per copy, so the results do not depend on the choice.
    ``threads=True`` always uses the threads from eight copies on, ``threads=False`` never. Fewer than eight copies
    always run in the calling thread. The module leaves numba's threading layer alone (numba's default, or
    ``NUMBA_THREADING_LAYER``; docs/performance.md compares them here). The workqueue layer does not allow two
    Python threads in a parallel region at the same moment, so the parallel step holds a module lock: vector envs
    stepped from several Python threads take turns in the kernel (safe, never concurrent).

    ## Arguments

    ``num_envs``, ``threads`` (above) and every keyword argument of the single environment (``scenario, operator,
    episode_seconds, action_mode, residual_scale, reward_weights, params, gains, controller_params,
    plant_randomization, substeps``), or ``config=`` a :class:`~pneutele_gym.envs.config.TeleopConfig` (with
    keywords besides it replacing its fields); ``render_mode`` must be ``None``. With ``plant_randomization`` each copy
    draws its own plant per episode from its own generator, as a single environment with that copy's seed does.

    ## Version History

    * v0: initial release.
    """

    metadata: dict[str, Any] = {"autoreset_mode": AutoresetMode.NEXT_STEP, "render_modes": []}

    def __init__(self, num_envs: int = 1, render_mode: str | None = None, *, threads: str | bool = "auto",
                 config: TeleopConfig | None = None, **kwargs: Any) -> None:
        if isinstance(num_envs, bool) or not isinstance(num_envs, (int, np.integer)) or num_envs < 1:
            raise ValueError(f"num_envs must be an integer >= 1, got {num_envs!r}")
        if not any(threads is m or (isinstance(m, str) and threads == m) for m in THREAD_MODES):
            raise ValueError(f"threads must be 'auto', True or False, got {threads!r}")
        cfg = make_config(config, **kwargs)
        if render_mode is not None or cfg.render_mode is not None:
            raise ValueError("the vector environment does not render; render_mode must be None, got "
                             f"{render_mode if render_mode is not None else cfg.render_mode!r}")
        #: The single environment that validates the options and draws each copy's scenario.
        self.template = PneumaticTeleopEnv(config=cfg)
        self._init_args = (num_envs, threads, cfg)  # what __setstate__ rebuilds the env from
        env = self.template
        if env.realism is not None:
            raise ValueError(
                "sensors, estimator, a non-ideal channel and observation='estimated' are options of the single "
                "environment (their Python loop does not run in the vector kernel); vectorize such environments "
                "with gymnasium's SyncVectorEnv or AsyncVectorEnv"
            )
        n = int(num_envs)
        self.num_envs = n
        self.render_mode = None
        self.single_observation_space = env.observation_space
        self.single_action_space = env.action_space
        model = env.model
        self.observation_space = spaces.Box(np.tile(model.obs_low, (n, 1)), np.tile(model.obs_high, (n, 1)),
                                            dtype=np.float32)
        self.action_space = spaces.Box(-1.0, 1.0, (n, 1), np.float32)
        self.max_steps = env.max_steps
        self.dt = env.dt

        self._ks = np.zeros(n, dtype=np.int64)
        # the info rows one per copy ((n, N_INFO), C order, as the single env's): the kernels see the same array
        # layout for every n (a column-major table is also C-contiguous at n = 1, and numba compiled every vector
        # kernel twice when a process used one copy and then several); the info dict's arrays are the rows of one
        # transposed copy of it
        self._bufs = new_buffers(env.substeps, n)
        self._info_rows = self._bufs.info
        # short names for the arrays of the buffers (the same arrays)
        self._x, self._ctl, self._obs = self._bufs.x, self._bufs.ctl, self._bufs.obs
        self._ext, self._dext = self._bufs.ext, self._bufs.dext
        # the bounds check and the physical-state guard, one row each of one array (one test of both per step)
        self._flags = np.ones((2, n), dtype=np.bool_)
        self._out = StepOutput(np.zeros(n), self._flags[0], self._flags[1])
        self._rew, self._inside, self._physical = self._out
        # each copy's plant (drawn per episode with plant_randomization), packed scenario and intended-position
        # profile, one per row, zero-padded (widened when needed, see _put_row)
        self._drives = Drive(np.tile(env.drive.par, (n, 1)), np.zeros((n, 64)), np.zeros((n, 3)))
        self._actions = np.zeros(n)
        self._take_fn = compiled_entry(take_actions, self._actions, np.ones(n, dtype=np.bool_), self._actions)
        # the kernels compiled for the types of these records (which never change; a widened row keeps them)
        self._step_fns = {}
        for kern in (vector_step, vector_step_serial):
            self._step_fns[kern] = compiled_entry(kern, np.ones(n, dtype=np.bool_), self._actions, self._ks, self._bufs,
                                                  self._drives, model, self._out)
        self._refresh_fn = compiled_entry(vector_refresh, np.ones(n, dtype=np.bool_), self._ks, self._bufs,
                                          self._drives, model)
        self._plants = [env.params] * n
        self._rngs: list[np.random.Generator | None] = [None] * n
        self._seeds: list[int | None] = [None] * n
        self._reals: list[Realization | None] = [None] * n
        self._python_copies: list[int] = []  # copies whose scenario has Python force functions
        self._threads = threads
        # wall seconds per copy of the last calls of each kernel (threads, calling thread), for threads="auto"
        self._timings: dict[bool, list[float]] = {True: [], False: []}
        self._calls = 0
        self._prefer_threads: bool | None = None
        self._autoreset = np.zeros(n, dtype=np.bool_)
        self._all_copies = np.ones(n, dtype=np.bool_)
        self._started = False

    # ------------------------------------------------------------------ pickling
    _COMPILED = ("_take_fn", "_step_fns", "_refresh_fn")

    def __getstate__(self) -> dict[str, Any]:
        """The configuration and the state of every copy, without the compiled entry points (numba dispatchers
        bound to this object's arrays do not pickle): :meth:`__setstate__` rebuilds those from the configuration."""
        state = {k: v for k, v in self.__dict__.items() if k not in self._COMPILED}
        return {"init_args": self._init_args, "state": state}

    def __setstate__(self, pickled: dict[str, Any]) -> None:
        """Rebuild the env from its configuration (the compiled kernels, and the views its buffers share), then
        restore every copy's state: an unpickled env steps on exactly as the original would."""
        num_envs, threads, config = pickled["init_args"]
        self.__init__(num_envs, None, threads=threads, config=config)  # type: ignore[misc]
        for name, saved in pickled["state"].items():
            fresh: Any = self.__dict__.get(name)
            if isinstance(saved, np.ndarray) and isinstance(fresh, np.ndarray) and saved.shape == fresh.shape:
                np.copyto(fresh, saved)  # into the fresh array: the views of it (info rows, flags) stay views
            elif (isinstance(saved, tuple) and hasattr(saved, "_fields") and type(saved) is type(fresh)
                  and all(isinstance(a, np.ndarray) and isinstance(b, np.ndarray) and a.shape == b.shape
                          for a, b in zip(saved, fresh, strict=True))):
                for a, b in zip(saved, fresh, strict=True):
                    np.copyto(b, a)
            else:  # plain values, and a record whose arrays were widened (the drives): taken as saved
                self.__dict__[name] = saved

    # ------------------------------------------------------------------ gymnasium API
    def reset(
        self, *, seed: int | list[int | None] | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        n = self.num_envs
        if seed is None:
            seeds: list[int | None] = [None] * n
        elif isinstance(seed, (int, np.integer)) and not isinstance(seed, bool):
            if seed < 0:
                raise SeedError(f"seed must be >= 0 (as numpy's SeedSequence and gymnasium's seeding require), got "
                                f"{int(seed)}")
            seeds = [int(seed) + i for i in range(n)]
        elif isinstance(seed, (list, tuple)):
            for j, s in enumerate(seed):
                if s is not None and (isinstance(s, bool) or not isinstance(s, (int, np.integer))):
                    raise TypeError(f"seed[{j}] must be None or a non-negative int, got {type(s).__name__} {s!r}")
                if s is not None and s < 0:
                    raise SeedError(f"seed[{j}] must be None or a non-negative int (as numpy's SeedSequence and "
                                    f"gymnasium's seeding require), got {int(s)}")
            seeds = [None if s is None else int(s) for s in seed]
            if len(seeds) != n:
                raise ValueError(f"seed must be None, an int or a list of {n} seeds, got a list of {len(seeds)}")
        else:
            raise TypeError(f"seed must be None, an int or a list of {n} seeds, got {type(seed).__name__}")
        options = dict(options) if options else {}
        mask = options.pop("reset_mask", None)
        if mask is None:
            mask = np.ones(n, dtype=np.bool_)
        else:
            mask = np.asarray(mask)
            if mask.shape != (n,) or mask.dtype != np.bool_:
                raise ValueError(f"options['reset_mask'] must be a bool array of shape ({n},), got {mask!r}")
            if not self._started and not mask.all():
                raise RuntimeError("the first reset() must reset every copy")
        if options:
            raise ValueError(f"unknown reset option(s) {sorted(options)}; known: ['reset_mask']")
        scratch = np.empty(12, dtype=np.uint64)
        rngs = self._rngs
        for i in np.flatnonzero(mask).tolist():
            seed_i, rng = seeds[i], rngs[i]
            if rng is not None and seed_i is not None:
                # reseeded in place: the state seeding.np_random(seed_i)'s new generator would start from (the
                # generators are the env's own; only their draws are used, not their seed_seq or spawn())
                rng.bit_generator.state = pcg64_seed_state(seed_i, scratch)
                self._seeds[i] = seed_i
            elif seed_i is not None or rng is None:
                rngs[i], self._seeds[i] = seeding.np_random(seed_i)
        self._reset_copies(mask)
        self._autoreset[mask] = False
        self._started = True
        return self._obs.copy(), self._info_dict(mask)

    def step(self, actions: Any) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, dict[str, Any]]:
        if not self._started:
            raise RuntimeError("call reset() before step()")
        n = self.num_envs
        shape = np.shape(actions) if isinstance(actions, np.ndarray) else np.asarray(actions).shape
        if shape not in ((n, 1), (n,)):
            raise ValueError(f"actions must have shape ({n}, 1) (one action per copy), got shape {shape}")
        arr = check_action_array(actions, shape, "actions").reshape(n)
        resetting = self._autoreset  # copies whose episode ended: reset now instead of stepped
        any_reset = bool(resetting.any())
        active = ~resetting if any_reset else self._all_copies
        # documented: actions outside the Box are clipped (into self._actions, in one compiled pass with the check)
        if not self._take_fn(arr if arr.flags.c_contiguous else np.ascontiguousarray(arr), active, self._actions):
            bad = np.flatnonzero(active & ~np.isfinite(arr))
            raise ValueError(f"actions must be finite; copies {bad[:10].tolist()} got {arr[bad[:10]].tolist()}")

        for i in self._python_copies:
            if active[i]:
                real = self._reals[i]
                assert real is not None
                sample_python_forces(real, self._ks[i] * self.dt, self.dt, self.template.stage_offsets,
                                     self._ext[i], self._dext[i])
        env = self.template
        n_active = n - int(resetting.sum()) if any_reset else n
        args = (active, self._actions, self._ks, self._bufs, self._drives, env.model, self._out)
        if n_active < PARALLEL_MIN_COPIES or self._threads is False:
            self._step_fns[vector_step_serial](*args)
        elif self._threads is True:
            self._step_in_threads(args)
        else:
            parallel = self._pick_threads()
            t0 = time.perf_counter()
            if parallel:
                self._step_in_threads(args)
            else:
                self._step_fns[vector_step_serial](*args)
            times = self._timings[parallel]
            times.append((time.perf_counter() - t0) / n_active)
            if len(times) > _TIMED:
                del times[0]
        # the kernel advanced self._ks of the stepped copies; the flags of the copies that did not step are True
        if not self._flags.all():
            if not self._inside.all():
                self._raise_outside(active)
            self._raise_unphysical()
        truncated = self._ks >= self.max_steps
        if any_reset:
            truncated &= active
            self._reset_copies(resetting)
            self._rew[resetting] = 0.0
        self._autoreset = truncated.copy()
        return self._obs.copy(), self._rew.copy(), np.zeros(n, dtype=np.bool_), truncated, self._info_dict(None)

    def close_extras(self, **kwargs: Any) -> None:
        self.template.close()

    # ------------------------------------------------------------------ helpers
    def _step_in_threads(self, args: tuple[Any, ...]) -> None:
        """The threaded kernel (one launch at a time in the process: ``_PARALLEL_LOCK``)."""
        with _PARALLEL_LOCK:
            self._step_fns[vector_step](*args)

    def _pick_threads(self) -> bool:
        """For ``threads="auto"``: True to run this step in numba's threads, False in the calling thread (each way
        is timed for its first calls, then the faster one runs, the other timed again now and then)."""
        self._calls += 1
        par, ser = self._timings[True], self._timings[False]
        if len(par) < _FIRST_CALLS:
            return True
        if len(ser) < _FIRST_CALLS:
            return False
        if self._prefer_threads is None or self._calls % _PROBE_EVERY == 0:
            # median wall time per copy of each way's last calls (the list is short: sorting costs little)
            self._prefer_threads = sorted(par)[len(par) // 2] <= sorted(ser)[len(ser) // 2]
            if self._calls % _PROBE_EVERY == 0:
                return not self._prefer_threads  # time the other way again
        return self._prefer_threads

    @property
    def uses_threads(self) -> bool:
        """Whether steps of eight or more copies run in numba's threads (``threads="auto"``: the way found faster
        so far; True until both ways were timed)."""
        if self._threads != "auto":
            return bool(self._threads)
        return True if self._prefer_threads is None else self._prefer_threads

    def _reset_copies(self, mask: np.ndarray) -> None:
        """Draw a new episode for every copy in ``mask`` (with its own generator) and compute its first signals."""
        env = self.template
        idx = np.flatnonzero(mask)
        copies = idx.tolist()
        rngs, reals, plants = self._rngs, self._reals, self._plants
        draw_realization, draw_plant = env.draw_realization, env.draw_plant
        scens: list[np.ndarray] = []
        xds: list[np.ndarray] = []
        pars: list[np.ndarray] = []
        states: list[np.ndarray] = []
        python_forces = False
        for i in copies:
            rng = rngs[i]
            assert rng is not None
            real = draw_realization(rng)
            reals[i] = real
            plants[i], par = draw_plant(rng)  # after the scenario's draws, as the single env
            pars.append(par)
            scens.append(real.packed)
            xds.append(pack_intended(real))
            states.append(real.initial_state)
            python_forces |= real.fh_fn is not None or real.fe_fn is not None
        if copies:
            if all(p is pars[0] for p in pars):
                self._drives.par[idx] = pars[0]  # the nominal plant (no randomization): one array for every copy
            else:
                self._drives.par[idx] = pars
            self._x[idx] = states
        self._put_rows("scen", idx, scens)
        self._put_rows("xd", idx, xds)
        self._ctl[idx] = 0.0
        self._ctl[idx, 1] = self._x[idx, X_XS] - self._x[idx, X_XM]
        self._ks[idx] = 0
        self._ext[idx] = 0.0
        self._dext[idx] = 0.0
        if python_forces:
            for i in copies:
                copy_real = reals[i]
                assert copy_real is not None
                if copy_real.has_python_forces:
                    sample_python_forces(copy_real, -self.dt, self.dt, env.stage_offsets, self._ext[i],
                                         self._dext[i])
        if python_forces or self._python_copies:
            self._python_copies = [i for i, r in enumerate(reals) if r is not None and r.has_python_forces]
        self._refresh_fn(mask, self._ks, self._bufs, self._drives, env.model)

    def _put_rows(self, name: str, idx: np.ndarray, packed: list[np.ndarray]) -> None:
        """Store the packed arrays ``packed`` in the rows ``idx`` of the 2-D array ``name`` of the drives (zero
        padded), widening it if needed."""
        table: np.ndarray = getattr(self._drives, name)
        if not packed:
            return
        lengths = np.fromiter(map(len, packed), dtype=np.int64, count=len(packed))
        width = int(lengths.max())
        if width > table.shape[1]:
            wider = np.zeros((table.shape[0], max(width, 2 * table.shape[1])))
            wider[:, : table.shape[1]] = table
            table = wider
            self._drives = self._drives._replace(**{name: table})
        _scatter_rows(table, idx, np.concatenate(packed), lengths)

    def _info_dict(self, mask: np.ndarray | None) -> dict[str, Any]:
        cols = self._info_rows.T.copy()  # one C-order row per key, of a fresh array: callers may keep what they get
        masks = np.empty((N_INFO, self.num_envs), dtype=np.bool_)
        masks[:] = True if mask is None else mask
        info: dict[str, Any] = dict(zip(INFO_NAMES, cols, strict=True))
        info["stop_hits"] = cols[INFO_STOPHITS].astype(np.int64)
        info.update(zip(_MASK_NAMES, masks, strict=True))
        return info

    def _raise_unphysical(self) -> None:
        i = int(np.flatnonzero(~self._physical)[0])
        raise FloatingPointError(
            f"copy {i}: a chamber pressure became <= 0 or the reward is not finite at t = {self._ks[i] * self.dt:.4f}"
            f" s (reward {self._rew[i]!r}, plant state {self._x[i]!r}): the integrator did not resolve these "
            "parameters; pass more substeps"
        )

    def _raise_outside(self, active: np.ndarray) -> None:
        i = int(np.flatnonzero(active & ~self._inside)[0])
        env = self.template
        obs = self._obs[i]
        low, high = env.model.obs_low, env.model.obs_high
        j = int(np.flatnonzero(~((obs >= low) & (obs <= high)))[0])
        raise FloatingPointError(
            f"copy {i}: observation {OBS_NAMES[j]!r} = {obs[j]!r} left its bound {high[j]!r} at "
            f"t = {self._ks[i] * self.dt:.4f} s (plant state {self._x[i]!r}): the simulation has left the physical "
            "range"
        )

    # ------------------------------------------------------------------ access
    @property
    def config(self) -> TeleopConfig:
        """The options every copy was made from (those of :attr:`template`)."""
        return self.template.config

    @property
    def realizations(self) -> list[Realization | None]:
        """The realized scenario of each copy's present episode."""
        return list(self._reals)

    @property
    def plant_params(self) -> list[Any]:
        """The plant (``PneumaticParams``) of each copy's present episode."""
        return list(self._plants)

    @property
    def np_random_seeds(self) -> list[int | None]:
        """The seed of each copy's generator (as ``np_random_seed`` of a single environment)."""
        return list(self._seeds)

    @property
    def buffers(self) -> CopyBuffers:
        """The arrays the compiled step updates in place, one row per copy (:class:`~pneutele_gym.envs.kernel.
        CopyBuffers` with a leading copy axis; ``buffers.info[i]`` is copy i's info row). Read them; a value written
        into ``buffers.x`` directly skips every check and is caught only by the step's guard against an unphysical
        state (that is how the guard is tested)."""
        return self._bufs

    @property
    def drives(self) -> Drive:
        """Each copy's packed scenario, intended-position table and plant parameters (:class:`~pneutele_gym.envs.
        kernel.Drive` with a leading copy axis; rows wider than a copy's own tables are zero-padded). Read only."""
        return self._drives

    @property
    def kernel_timings(self) -> dict[bool, list[float]]:
        """For ``threads="auto"``: the wall times per copy [s] of the recent calls of the threaded (True) and the
        serial (False) kernel that the choice between them is made from (copies of the lists)."""
        return {k: list(v) for k, v in self._timings.items()}

    @property
    def times(self) -> np.ndarray:
        """Simulated time of each copy's present sample [s]."""
        return self._ks * self.dt
