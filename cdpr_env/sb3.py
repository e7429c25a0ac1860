"""A stable-baselines3 ``VecEnv`` over the native batched core (same-step
autoreset, ``terminal_observation`` and ``TimeLimit.truncated`` in the infos)."""
from __future__ import annotations

import weakref
from typing import Any, Sequence

import numpy as np
from stable_baselines3.common.vec_env.base_vec_env import VecEnv

from cdpr_env import _core
from cdpr_env.env import TERMINATION_REASONS, parse_reset_options
from cdpr_env.vector import CableRobotVectorEnv, CableRobotVectorEnvV1, core_seeds


class _SubEnv:
    """What ``get_attr``/``set_attr``/``env_method`` see as sub-env ``i``."""

    def __init__(self, parent: "CableRobotSB3VecEnv", index: int, attrs: dict[str, Any]):
        # A weak reference: no cycle keeps the adapter (and its threads) alive.
        self._parent, self._index = weakref.proxy(parent), index
        self.__dict__.update(attrs)

    def state(self) -> np.ndarray:
        return self._parent._vec._core.state(self._index)

    def reset(self, options: dict[str, Any] | None = None) -> np.ndarray:
        obs = np.zeros(self._parent._vec._core.obs_dim, np.float32)
        self._parent._vec._core.reset_one(self._index, obs, parse_reset_options(options))
        return obs


class CableRobotSB3VecEnv(VecEnv):
    """``CableRobotSB3VecEnv(num_envs, **env_kwargs)``: the arguments of
    :class:`cdpr_env.env.CableRobotEnv` plus ``num_threads``."""

    _vector_env = CableRobotVectorEnv

    def __init__(self, num_envs: int = 1, **kwargs: Any):
        self._vec = v = self._vector_env(num_envs, same_step=True, copy=False, **kwargs)
        attrs = dict(render_mode=None, action_mode=v.action_mode, task=v.task,
                     observation_space=v.single_observation_space,
                     action_space=v.single_action_space)
        # Before the base class's __init__, which reads render_mode through get_attr.
        self._subs = [_SubEnv(self, i, dict(attrs)) for i in range(num_envs)]
        super().__init__(num_envs, v.single_observation_space, v.single_action_space)
        self._actions: np.ndarray | None = None
        self._seeded = False

    def reset(self):
        seeds = self._seeds
        if any(s is not None for s in seeds) or not self._seeded:
            self._vec._core.seed(core_seeds(seeds if seeds[0] is not None else None, self.num_envs))
            self._seeded = True
        opts = self._options[0] if self._options and self._options[0] else None
        self._vec._core.reset(self._vec._obs, parse_reset_options(opts))
        self._reset_seeds()
        self._reset_options()
        plants, gains = self._vec.episode_plants(), self._vec.current_gains()
        names = self._vec.plant_names
        k = names.index("plant.K")
        self.reset_infos = [{"time": 0.0, "gains": dict(zip(_core.GAIN_NAMES, gains[i].tolist())),
                             "plant": dict(zip(names, plants[i].tolist())),
                             "stiffness": float(plants[i, k])} for i in range(self.num_envs)]
        return self._vec._obs.copy()

    def step_async(self, actions: np.ndarray) -> None:
        self._actions = np.asarray(actions).reshape(self.num_envs, -1)

    def step_wait(self):
        v = self._vec
        v._core.step(np.ascontiguousarray(self._actions, dtype=np.float64), v._obs, v._reward,
                     v._term, v._trunc, v._info, v._final, v._has_final)
        dones = v._term | v._trunc
        infos = []
        names = v.info_columns
        for i in range(self.num_envs):
            info: dict[str, Any] = {n: float(v._info[i, j]) for j, n in enumerate(names)}
            info["termination_reason"] = TERMINATION_REASONS[int(v._info[i, names.index("termination")])]
            info["gains"] = {g: info["gain_" + g] for g in _core.GAIN_NAMES}
            info["TimeLimit.truncated"] = bool(v._trunc[i] and not v._term[i])
            if v._has_final[i]:
                info["terminal_observation"] = v._final[i].copy()
            infos.append(info)
        return v._obs.copy(), v._reward.astype(np.float32), dones, infos

    def close(self) -> None:
        self._vec.close()

    def _indices(self, indices) -> Sequence[int]:
        if indices is None:
            return range(self.num_envs)
        if isinstance(indices, int):
            return [indices]
        return indices

    def get_attr(self, attr_name: str, indices=None) -> list[Any]:
        return [getattr(self._subs[i], attr_name) for i in self._indices(indices)]

    def set_attr(self, attr_name: str, value: Any, indices=None) -> None:
        for i in self._indices(indices):
            setattr(self._subs[i], attr_name, value)

    def env_method(self, method_name: str, *method_args, indices=None, **method_kwargs) -> list[Any]:
        return [getattr(self._subs[i], method_name)(*method_args, **method_kwargs)
                for i in self._indices(indices)]

    def env_is_wrapped(self, wrapper_class, indices=None) -> list[bool]:
        return [False for _ in self._indices(indices)]


class CableRobotSB3VecEnvV1(CableRobotSB3VecEnv):
    """``CableRobotSB3VecEnvV1(num_envs, **env_kwargs)``: ``CableRobot-v1``
    (arguments and defaults of :class:`cdpr_env.env.CableRobotEnvV1`) as an
    SB3 ``VecEnv``."""

    _vector_env = CableRobotVectorEnvV1
