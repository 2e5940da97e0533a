"""``LearnedRewardWrapper``: a learned reward in place of the env's, the true one kept."""

from __future__ import annotations

import gymnasium
import numpy as np

from .gymnasium_envs import ContextTask
from .reward import LearnedReward, phase_of_step


class LearnedRewardWrapper(gymnasium.Wrapper):
    """Gives the agent ``reward`` (a :class:`LearnedReward` or a run directory) of the
    transition it just made, in ``context`` (default: the context of a ``contrairl/...``
    env), counting steps since the reset for the phase. The env's own reward stays in
    ``info["original_env_rew"]``, as imitation's ``RewardVecEnvWrapper`` keeps it.

    ``add_shift`` (default ``True``) adds the run's ``run.reward_shift`` per step, so the
    agent sees what the run's own SAC trained on.

    For Stable-Baselines3: ``make_vec_env(env_id, n_envs, wrapper_class=LearnedRewardWrapper,
    wrapper_kwargs={"reward": run_dir})``.
    """

    def __init__(self, env: gymnasium.Env, reward, context: str | None = None, add_shift: bool = True):
        super().__init__(env)
        self.learned = reward if isinstance(reward, LearnedReward) else LearnedReward(reward)
        if context is None:
            task = _find_task(env)
            if task is None:
                raise ValueError(
                    "the env is not a contrairl context env: pass context= (a name from "
                    "LearnedReward.contexts)"
                )
            context = task.context
        self.context = self.learned.ensure_context(context)
        self.add_shift = add_shift
        self._obs = None
        self._t = 0

    def reset(self, **kwargs):
        obs, info = self.env.reset(**kwargs)
        self._obs = np.asarray(obs, dtype=np.float64).copy()
        self._t = 0
        return obs, info

    def step(self, action):
        if self._obs is None:
            raise RuntimeError("call reset() before step()")
        obs, true_reward, terminated, truncated, info = self.env.step(action)
        self._t += 1
        r = self.learned.reward(
            self.context,
            self._obs,
            obs,
            phase_of_step(self._t),
            bool(terminated),
            add_shift=self.add_shift,
        )
        info["original_env_rew"] = true_reward
        self._obs = np.asarray(obs, dtype=np.float64).copy()
        return obs, float(r[0]), terminated, truncated, info


def _find_task(env):
    e = env
    while True:
        if isinstance(e, ContextTask):
            return e
        if not hasattr(e, "env"):
            return None
        e = e.env
