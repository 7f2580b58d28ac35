"""Gymnasium environments over sf-train's simulators (stepped in Rust).

- ``ReacherEnv`` (``sf_gpi/Reacher-v0``): the two-link reacher with the 9 discrete torque
  actions; ``ReacherContinuousEnv`` (``sf_gpi/ReacherContinuous-v0``): the same arm with the
  torque box ``Box(-1, 1, (2,))``. Observation ``[cos θ1, sin θ1, cos θ2, sin θ2, θ̇1, θ̇2]``;
  the reward of task ``w`` is ``φ·w`` with ``φ_k = 1 − ‖tip − target_k‖`` over the 12 targets,
  and ``info["phi"]`` holds φ. An episode is 100 control steps, then ``truncated``.
- ``TabularEnv`` (``sf_gpi/Tabular-v0``): any MDP in the project's JSON format; ``terminated``
  on reaching an absorbing state.
- ``ReacherVectorEnv``: ``n`` reachers stepped in one Rust call (``gymnasium.vector``,
  next-step autoreset).

``w`` is given to ``gymnasium.make(..., w=[...])`` or per episode in
``reset(options={"w": [...]})``; by default the reacher's ``w`` is target 0 (a training task)
and a tabular MDP's its first training task. ``reset(seed=s)`` starts the same episode as
``sf-train reacher rollout --seed s``.
"""

from __future__ import annotations

from typing import Any, Optional

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from ._sf_gpi import ReacherBatch, ReacherSim, TabularSim

FEATURES = 12
OBS_LOW = np.array([-1.0, -1.0, -1.0, -1.0, -np.inf, -np.inf])
OBS_HIGH = -OBS_LOW


def _task(w, d: int, name: str) -> np.ndarray:
    """A task vector of d finite floats, or a ValueError naming what is wrong."""
    arr = np.asarray(w, dtype=np.float64)
    if arr.shape != (d,):
        raise ValueError(f"{name} must have {d} weights, got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} has a weight that is NaN or infinite: {arr.tolist()}")
    return arr


def _seed_of(env: gym.Env, seed: Optional[int]) -> int:
    """The Rust episode seed: `seed` itself when given (as `sf-train reacher rollout --seed`),
    else the next draw from the environment's own generator."""
    if seed is not None:
        if seed < 0 or seed >= 2**64:
            raise ValueError(f"seed {seed}: must be in 0..2**64")
        return int(seed)
    return int(env.np_random.integers(0, 2**63))


class _ReacherBase(gym.Env):
    metadata = {"render_modes": []}

    def __init__(self, w=None):
        self._sim = ReacherSim()
        self.observation_space = spaces.Box(OBS_LOW, OBS_HIGH, dtype=np.float64)
        one_hot = np.zeros(FEATURES)
        one_hot[0] = 1.0
        self.w = one_hot if w is None else _task(w, FEATURES, "w")

    def reset(self, *, seed: Optional[int] = None, options: Optional[dict] = None):
        """Starts an episode (from ``seed`` as ``sf-train reacher rollout --seed``); ``options``
        may set ``"w"``. Info: ``"state"``, the raw ``[θ1, θ2, θ̇1, θ̇2]``."""
        super().reset(seed=seed)
        if options and "w" in options:
            self.w = _task(options["w"], FEATURES, 'options["w"]')
        obs = self._sim.reset(_seed_of(self, seed))
        return obs, {"state": np.array(self._sim.state)}

    def _out(self, obs, phi, time_limit):
        reward = float(phi @ self.w)
        return obs, reward, False, bool(time_limit), {"phi": phi, "state": np.array(self._sim.state)}


class ReacherEnv(_ReacherBase):
    """The reacher with 9 discrete actions: each joint's torque in {−1, 0, +1} × scale,
    action ``k`` = (shoulder ``k // 3 − 1``, elbow ``k % 3 − 1``) as in sf-train."""

    def __init__(self, w=None):
        super().__init__(w)
        self.action_space = spaces.Discrete(9)

    def step(self, action):
        """One control step with action 0..8 (another is a ValueError); reward ``φ·w``, info
        ``"phi"`` and ``"state"``; truncated after 100 steps."""
        return self._out(*self._sim.step(int(action)))


class ReacherContinuousEnv(_ReacherBase):
    """The reacher with the torque box ``Box(-1, 1, (2,))`` (the 9 discrete actions are its
    points with components in {−1, 0, 1}). An action outside the box is a ValueError, never
    clipped."""

    def __init__(self, w=None):
        super().__init__(w)
        self.action_space = spaces.Box(-1.0, 1.0, shape=(2,), dtype=np.float32)

    def step(self, action):
        """One control step with torques ``action`` in ``[-1, 1]²`` (× the torque scale)."""
        a = np.asarray(action, dtype=np.float64).reshape(-1)
        if a.shape != (2,):
            raise ValueError(f"action must have 2 components, got shape {np.shape(action)}")
        return self._out(*self._sim.step_continuous([float(a[0]), float(a[1])]))


class TabularEnv(gym.Env):
    """A finite MDP in the project's JSON format (``mdp``: a path, or the JSON text)."""

    metadata = {"render_modes": []}

    def __init__(self, mdp: str, w=None):
        text = str(mdp)
        self._sim = TabularSim.from_json(text) if text.lstrip().startswith("{") else TabularSim.load(text)
        self.observation_space = spaces.Discrete(self._sim.states)
        self.action_space = spaces.Discrete(self._sim.actions)
        d = self._sim.features
        self.w = _task(self._sim.train_tasks[0] if w is None else w, d, "w")
        self.gamma = self._sim.gamma

    def reset(self, *, seed: Optional[int] = None, options: Optional[dict] = None):
        """Starts an episode in a uniformly random non-absorbing state."""
        super().reset(seed=seed)
        if options and "w" in options:
            self.w = _task(options["w"], self._sim.features, 'options["w"]')
        return int(self._sim.reset(_seed_of(self, seed))), {}

    def step(self, action):
        """Takes ``action``: reward ``φ(s, a)·w``, terminated on an absorbing state."""
        s, phi, absorbed = self._sim.step(int(action))
        return int(s), float(phi @ self.w), bool(absorbed), False, {"phi": phi}


class ReacherVectorEnv(VectorEnv):
    """``num_envs`` reachers (discrete, or ``continuous=True``) stepped in one Rust call per
    step, with Gymnasium's next-step autoreset: the step after an episode's last returns the
    next episode's first observation (reward 0). Environment ``i`` is reset from
    ``seed + i``, and later episodes from ``seed + i + k·num_envs``."""

    metadata = {"autoreset_mode": AutoresetMode.NEXT_STEP, "render_modes": []}

    def __init__(self, num_envs: int, w=None, continuous: bool = False):
        self.num_envs = int(num_envs)
        self._batch = ReacherBatch(self.num_envs)
        self.continuous = continuous
        self.single_observation_space = spaces.Box(OBS_LOW, OBS_HIGH, dtype=np.float64)
        self.single_action_space = (
            spaces.Box(-1.0, 1.0, shape=(2,), dtype=np.float32) if continuous else spaces.Discrete(9)
        )
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self.action_space = batch_space(self.single_action_space, self.num_envs)
        one_hot = np.zeros(FEATURES)
        one_hot[0] = 1.0
        self.w = one_hot if w is None else _task(w, FEATURES, "w")

    def reset(self, *, seed: Optional[int] = None, options: Optional[dict] = None):
        """Resets every reacher, ``i`` from ``seed + i``."""
        super().reset(seed=seed)
        if options and "w" in options:
            self.w = _task(options["w"], FEATURES, 'options["w"]')
        return self._batch.reset(_seed_of(self, seed)), {}

    def step(self, actions):
        """Steps every reacher in one Rust call; info ``"phi"`` is ``[n, 12]``."""
        if self.continuous:
            obs, phi, limit, restarted = self._batch.step_continuous(np.asarray(actions, dtype=np.float64))
        else:
            obs, phi, limit, restarted = self._batch.step(np.asarray(actions, dtype=np.int64))
        reward = phi @ self.w
        reward[restarted] = 0.0
        terminated = np.zeros(self.num_envs, dtype=bool)
        return obs, reward, terminated, limit, {"phi": phi}


def register() -> None:
    """Registers the environments with Gymnasium (done on ``import sf_gpi``)."""
    for name, entry, vec in (
        ("sf_gpi/Reacher-v0", "sf_gpi.envs:ReacherEnv", "sf_gpi.envs:_vector_discrete"),
        ("sf_gpi/ReacherContinuous-v0", "sf_gpi.envs:ReacherContinuousEnv", "sf_gpi.envs:_vector_continuous"),
        ("sf_gpi/Tabular-v0", "sf_gpi.envs:TabularEnv", None),
    ):
        if name not in gym.registry:
            gym.register(id=name, entry_point=entry, vector_entry_point=vec)


# `gymnasium.make_vec(id, num_envs, vectorization_mode="vector_entry_point", w=...)`.
def _vector_discrete(num_envs: int, w=None, **_: Any) -> ReacherVectorEnv:
    return ReacherVectorEnv(num_envs, w=w, continuous=False)


def _vector_continuous(num_envs: int, w=None, **_: Any) -> ReacherVectorEnv:
    return ReacherVectorEnv(num_envs, w=w, continuous=True)
