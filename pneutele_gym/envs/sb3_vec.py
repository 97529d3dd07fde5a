"""stable-baselines3 on the natively vectorized environment: :class:`SB3VecEnv`, an SB3 ``VecEnv``.

SB3 trains on its own ``VecEnv`` interface, not gymnasium's: ``step`` returns ``(obs, rewards, dones, infos)``
with ``infos`` a list of dicts, and a copy whose episode ends is reset at once, its last observation kept in
``infos[i]["terminal_observation"]`` (``DummyVecEnv``'s convention). This adapter gives that interface to
:class:`pneutele_gym.envs.vector_env.PneumaticTeleopVectorEnv`: after a step in which copies finished, it
resets exactly those copies (``reset_mask``), so the copies follow what ``DummyVecEnv`` of single environments
gives, step for step::

    from stable_baselines3 import PPO
    from stable_baselines3.common.vec_env import VecMonitor, VecNormalize
    from pneutele_gym.envs.sb3_vec import SB3VecEnv

    venv = VecNormalize(VecMonitor(SB3VecEnv(num_envs=64, scenario="mixed")))
    PPO("MlpPolicy", venv).learn(100_000)

Building one Python dict per copy and step is the price of SB3's ``infos`` list. The dicts hold only what SB3
reads (``TimeLimit.truncated``, and ``terminal_observation`` at an episode end); ``info_keys`` adds physical
signals from the environment's info (for instance ``("e", "u_applied")``).
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from typing import Any

import gymnasium as gym
import numpy as np
from stable_baselines3.common.vec_env.base_vec_env import VecEnv, VecEnvIndices, VecEnvObs, VecEnvStepReturn

from pneutele_gym.envs.config import TeleopConfig
from pneutele_gym.envs.kernel import INFO_NAMES
from pneutele_gym.envs.vector_env import PneumaticTeleopVectorEnv


class SB3VecEnv(VecEnv):
    """An SB3 ``VecEnv`` of ``num_envs`` copies of ``PneumaticTeleop-v0``, stepped by the native vector env.

    Args:
        venv: an existing :class:`PneumaticTeleopVectorEnv` to adapt; otherwise one is built from ``num_envs``,
            ``config`` and ``env_kwargs``.
        num_envs: number of copies (when ``venv`` is not given).
        info_keys: keys of the environment's info to copy into each copy's ``infos`` dict every step.
        config: the copies' :class:`~pneutele_gym.envs.config.TeleopConfig` (when ``venv`` is not given).
        **env_kwargs: keyword arguments of ``PneumaticTeleop-v0`` (``scenario``, ``action_mode``, ...): the fields
            of the config, or, with ``config``, the fields replaced in it.

    Seeding follows SB3: ``seed(s)`` makes the next ``reset()`` seed copy ``i`` with ``s + i``. All copies share
    one configuration: ``get_attr`` and ``env_method`` read from and call the single environment that holds it
    (``venv.template``), and ``set_attr`` is not supported.
    """

    def __init__(
        self,
        venv: PneumaticTeleopVectorEnv | None = None,
        *,
        num_envs: int | None = None,
        info_keys: Sequence[str] = (),
        config: TeleopConfig | None = None,
        **env_kwargs: Any,
    ) -> None:
        if venv is None:
            venv = PneumaticTeleopVectorEnv(num_envs=1 if num_envs is None else num_envs, config=config, **env_kwargs)
        elif num_envs is not None or config is not None or env_kwargs:
            raise ValueError("pass either venv or num_envs, a config and environment keyword arguments, not both")
        if not isinstance(venv, PneumaticTeleopVectorEnv):
            raise TypeError(f"venv must be a PneumaticTeleopVectorEnv, got {type(venv).__name__}")
        unknown = [k for k in info_keys if k not in INFO_NAMES]
        if unknown:
            raise ValueError(f"unknown info key(s) {unknown}; known: {list(INFO_NAMES)}")
        self.venv = venv
        self.info_keys = tuple(info_keys)
        self._actions: np.ndarray | None = None
        super().__init__(venv.num_envs, venv.single_observation_space, venv.single_action_space)

    # ------------------------------------------------------------------ VecEnv API
    def reset(self) -> VecEnvObs:
        seeds = None if all(s is None for s in self._seeds) else list(self._seeds)
        obs, info = self.venv.reset(seed=seeds)
        self.reset_infos = self._split(info, np.ones(self.num_envs, dtype=np.bool_))
        self._reset_seeds()
        self._reset_options()
        return obs

    def step_async(self, actions: np.ndarray) -> None:
        self._actions = actions

    def step_wait(self) -> VecEnvStepReturn:
        if self._actions is None:
            raise RuntimeError("step_async() must be called before step_wait()")
        obs, rewards, terminated, truncated, info = self.venv.step(self._actions)
        self._actions = None
        dones = terminated | truncated
        infos = [{"TimeLimit.truncated": False} for _ in range(self.num_envs)]
        for key in self.info_keys:
            for i, v in enumerate(info[key].tolist()):
                infos[i][key] = v
        done_idx = np.flatnonzero(dones)
        if done_idx.size:
            for i in done_idx.tolist():
                infos[i]["TimeLimit.truncated"] = bool(truncated[i] and not terminated[i])
                infos[i]["terminal_observation"] = obs[i].copy()
            obs, reset_info = self.venv.reset(options={"reset_mask": dones})
            for i, d in zip(done_idx.tolist(), self._split(reset_info, dones, done_idx), strict=True):
                self.reset_infos[i] = d
        return obs, rewards.astype(np.float32), dones, infos

    def close(self) -> None:
        self.venv.close()

    def get_attr(self, attr_name: str, indices: VecEnvIndices = None) -> list[Any]:
        value = getattr(self.venv.template, attr_name)
        return [value for _ in self._get_indices(indices)]

    def set_attr(self, attr_name: str, value: Any, indices: VecEnvIndices = None) -> None:
        raise NotImplementedError("the copies share one configuration; build a new SB3VecEnv to change it")

    def env_method(self, method_name: str, *method_args: Any, indices: VecEnvIndices = None,
                   **method_kwargs: Any) -> list[Any]:
        method = getattr(self.venv.template, method_name)
        return [method(*method_args, **method_kwargs) for _ in self._get_indices(indices)]

    def env_is_wrapped(self, wrapper_class: type[gym.Wrapper], indices: VecEnvIndices = None) -> list[bool]:
        return [False for _ in self._get_indices(indices)]

    # ------------------------------------------------------------------ helpers
    def _get_indices(self, indices: VecEnvIndices) -> Iterable[int]:
        if indices is None:
            return range(self.num_envs)
        if isinstance(indices, int):
            return [indices]
        return indices

    def _split(self, info: dict[str, Any], mask: np.ndarray, idx: np.ndarray | None = None) -> list[dict[str, Any]]:
        """Per-copy dicts of the requested info keys for the copies in ``mask`` (in index order)."""
        rows = np.flatnonzero(mask) if idx is None else idx
        return [{key: info[key][i].item() for key in self.info_keys} for i in rows]
