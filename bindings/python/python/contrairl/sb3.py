"""``LearnedRewardVecEnvWrapper``: the learned reward on a Stable-Baselines3 ``VecEnv``, the
rewards of all its envs in one batched call per step.

Needs ``stable-baselines3`` (``pip install stable-baselines3``); ``import contrairl`` does not
import this module.
"""

from __future__ import annotations

import numpy as np

try:
    from stable_baselines3.common.vec_env import VecEnvWrapper
except ImportError as e:  # pragma: no cover - the message is the point
    raise ImportError(
        "contrairl.sb3 needs Stable-Baselines3: pip install stable-baselines3"
    ) from e

from .reward import LearnedReward, phase_of_step


class LearnedRewardVecEnvWrapper(VecEnvWrapper):
    """Gives every env of ``venv`` the learned ``reward`` (a :class:`contrairl.LearnedReward`
    or a run directory) of the transition it just made, as
    :class:`contrairl.LearnedRewardWrapper` does for one env, keeping the env's own reward in
    ``info["original_env_rew"]`` (imitation's ``RewardVecEnvWrapper`` does the same).

    ``context`` defaults to the context of the envs, which must be ``contrairl/...`` envs of
    one context. At an episode's end the transition's next state is SB3's
    ``info["terminal_observation"]``, terminated unless ``info["TimeLimit.truncated"]``.
    """

    def __init__(self, venv, reward, context: str | None = None, add_shift: bool = True):
        super().__init__(venv)
        self.learned = reward if isinstance(reward, LearnedReward) else LearnedReward(reward)
        if context is None:
            found = set(venv.env_method("get_wrapper_attr", "context"))
            if len(found) != 1:
                raise ValueError(
                    f"the envs hold contexts {sorted(found)}: pass context= (one context per VecEnv)"
                )
            context = found.pop()
        self.context = self.learned.ensure_context(context)
        self.add_shift = add_shift
        self._obs = None
        self._t = np.zeros(self.num_envs, dtype=np.int64)

    def reset(self):
        obs = self.venv.reset()
        self._obs = np.array(obs, dtype=np.float64)
        self._t[:] = 0
        return obs

    def step_wait(self):
        obs, true_rewards, dones, infos = self.venv.step_wait()
        next_obs = np.array(obs, dtype=np.float64)
        terminated = np.zeros(self.num_envs, dtype=bool)
        for i in np.flatnonzero(dones):
            next_obs[i] = infos[i]["terminal_observation"]
            terminated[i] = not infos[i].get("TimeLimit.truncated", False)
        self._t += 1
        rewards = self.learned.reward(
            self.context,
            self._obs,
            next_obs,
            phase_of_step(self._t),
            terminated,
            add_shift=self.add_shift,
        )
        for i, info in enumerate(infos):
            info["original_env_rew"] = true_rewards[i]
        self._obs = np.array(obs, dtype=np.float64)
        self._t[dones] = 0
        return obs, rewards.astype(np.float32), dones, infos
