"""The SB3 VecEnv form of the learned reward gives each env what the single-env wrapper gives
it, across episode ends (runs where Stable-Baselines3 is installed; the package's own test
environment does without PyTorch)."""

import gymnasium
import numpy as np
import pytest

import contrairl

pytest.importorskip("stable_baselines3")
from stable_baselines3.common.vec_env import DummyVecEnv  # noqa: E402

from contrairl.sb3 import LearnedRewardVecEnvWrapper  # noqa: E402

CONTEXT = "swimmer/all-joints/backward"


def test_batched_rewards_equal_the_single_env_wrapper(tiny_runs):
    reward = contrairl.LearnedReward(tiny_runs["contrairl"])
    short = lambda: gymnasium.make(contrairl.env_id(CONTEXT), max_episode_steps=30)  # noqa: E731
    venv = LearnedRewardVecEnvWrapper(DummyVecEnv([short, short]), reward)
    venv.seed(3)
    venv.reset()
    singles = [contrairl.LearnedRewardWrapper(short(), reward) for _ in range(2)]
    for i, s in enumerate(singles):
        s.reset(seed=3 + i)
    rng = np.random.default_rng(0)
    for _ in range(70):  # two episode ends per env
        a = rng.uniform(-1, 1, size=(2, 2)).astype(np.float32)
        _, r, dones, infos = venv.step(a)
        for i, s in enumerate(singles):
            _, r1, term, trunc, info = s.step(a[i])
            assert r[i] == np.float32(r1)
            assert infos[i]["original_env_rew"] == info["original_env_rew"]
            if term or trunc:
                s.reset(seed=None)
        assert venv.context == CONTEXT
