"""The paper's contexts as Gymnasium envs.

Each context ``<env>/<dynamics>/<goal>`` of the shipped tables is registered as
``contrairl/<Env>-<dynamics>-<goal>-v0`` (e.g. ``contrairl/HalfCheetah-back-leg-run-forward-v0``):
Gymnasium's own v5 env (the same MJCF the Rust envs compile) under a wrapper that holds the
context's disabled actuators at 0 and rewards its goal — the velocity along the goal's
direction, or ``v* - |v - v*|`` for a walk goal — in place of the v5 forward term. The other
reward terms, the observation, resets, termination and the 1000-step limit are v5's.
"""

from __future__ import annotations

import functools

import gymnasium
import numpy as np

from . import _native
from ._native import MAX_EPISODE_STEPS

NAMESPACE = "contrairl"


@functools.lru_cache(maxsize=1)
def _table():
    return {c["name"]: c for env in _native.envs() for c in _native.contexts(env)}


def env_id(context: str) -> str:
    """The Gymnasium id of a context name, e.g. ``halfcheetah/back-leg/run-forward`` ->
    ``contrairl/HalfCheetah-back-leg-run-forward-v0``."""
    info = _context(context)
    base = info["gym_id"].rsplit("-v", 1)[0]
    return f"{NAMESPACE}/{base}-{info['dynamics']}-{info['goal']}-v0"


def env_ids() -> list[str]:
    """Every registered context id, in table order per env."""
    return [env_id(name) for name in _table()]


def context_of_env_id(gym_id: str) -> str:
    """The context name of a registered id (``KeyError`` for another id)."""
    for name in _table():
        if env_id(name) == gym_id:
            return name
    raise KeyError(f"{gym_id} is not a contrairl context id; contrairl.env_ids() lists them")


def _context(name: str) -> dict:
    table = _table()
    if name not in table:
        raise KeyError(
            f"unknown context {name!r}; contexts look like 'halfcheetah/back-leg/run-forward' "
            "(contrairl.contexts(env) lists them)"
        )
    return table[name]


class ContextTask(gymnasium.Wrapper):
    """A context's dynamics and goal on a Gymnasium v5 locomotion env (see the module doc).

    ``info`` keeps v5's keys; ``reward_forward`` is the context's forward term and
    ``context`` its name. The action given to the simulator (and its control cost) has the
    disabled actuators at 0, as in the Rust envs.
    """

    def __init__(self, env: gymnasium.Env, context: str):
        super().__init__(env)
        info = _context(context)
        self.context = info["name"]
        self.split = info["split"]
        self._disabled = np.asarray(info["disabled_actuators"], dtype=np.intp)
        self._direction = tuple(float(d) for d in info["direction"])
        self._target_speed = info["target_speed"]

    def forward_term(self, vx: float, vy: float) -> float:
        v = vx * self._direction[0] + vy * self._direction[1]
        if self._target_speed is None:
            return v
        return self._target_speed - abs(v - self._target_speed)

    def step(self, action):
        a = np.array(action, dtype=np.float32)
        a[self._disabled] = 0.0
        obs, _, terminated, truncated, info = self.env.step(a)
        vx = float(info["x_velocity"])
        vy = float(info.get("y_velocity", 0.0))
        forward = self.forward_term(vx, vy)
        survive = float(info.get("reward_survive", 0.0))
        ctrl = float(info["reward_ctrl"])
        contact = float(info.get("reward_contact", 0.0))
        # the Rust envs' order: (forward + healthy) - (ctrl cost + contact cost)
        reward = (forward + survive) - (-ctrl + -contact)
        info["reward_forward"] = forward
        info["context"] = self.context
        return obs, reward, terminated, truncated, info


def make_context_env(context: str, **kwargs) -> gymnasium.Env:
    """The env of ``context`` without Gymnasium's time limit (``gymnasium.make`` of its id
    adds it); ``kwargs`` go to the v5 env (e.g. ``render_mode``)."""
    info = _context(context)
    creator = gymnasium.envs.registration.load_env_creator(gymnasium.spec(info["gym_id"]).entry_point)
    return ContextTask(creator(**kwargs), context)


def register_envs() -> None:
    """Registers every context id with Gymnasium (done by ``import contrairl``)."""
    for name in _table():
        gym_id = env_id(name)
        if gym_id in gymnasium.registry:
            continue
        gymnasium.register(
            id=gym_id,
            entry_point="contrairl.gymnasium_envs:make_context_env",
            kwargs={"context": name},
            max_episode_steps=MAX_EPISODE_STEPS,
        )
