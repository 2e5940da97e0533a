"""Stable-Baselines3's SAC on a context with a run's learned reward, then its true return.

    python sb3_sac_on_learned_reward.py RUN_DIR CONTEXT [--steps N] [--seed S]

e.g. `runs/halfcheetah-quick-seed0 halfcheetah/back-leg/run-forward` (a target context of
the run's table). The agent only ever sees the learned reward (`LearnedRewardWrapper`, the
run's `run.reward_shift` added as the run's own SAC had it); the env's true reward is kept in
`info["original_env_rew"]` and reported per training episode, then the trained agent's
deterministic return on 5 evaluation episodes of the unwrapped context env. Needs
`pip install stable-baselines3` (PyTorch) beside the `contrairl` package.
"""

import argparse

import gymnasium as gym
import numpy as np
from stable_baselines3 import SAC
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.env_util import make_vec_env

import contrairl


class TrueReturn(BaseCallback):
    """Sums `info["original_env_rew"]` over each training episode."""

    def __init__(self):
        super().__init__()
        self.running, self.returns = 0.0, []

    def _on_step(self) -> bool:
        info = self.locals["infos"][0]
        self.running += info["original_env_rew"]
        if self.locals["dones"][0]:
            self.returns.append(self.running)
            print(f"episode {len(self.returns)}: true return {self.running:.1f}", flush=True)
            self.running = 0.0
        return True


def main():
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("run_dir")
    p.add_argument("context")
    p.add_argument("--steps", type=int, default=50_000)
    p.add_argument("--seed", type=int, default=0)
    args = p.parse_args()

    reward = contrairl.LearnedReward(args.run_dir)
    print(reward)
    env_id = contrairl.env_id(args.context)
    train_env = make_vec_env(
        env_id,
        n_envs=1,
        seed=args.seed,
        wrapper_class=contrairl.LearnedRewardWrapper,
        wrapper_kwargs={"reward": reward},
    )
    agent = SAC("MlpPolicy", train_env, seed=args.seed, verbose=0)
    agent.learn(total_timesteps=args.steps, callback=TrueReturn())

    env = gym.make(env_id)
    returns = []
    for episode in range(5):
        obs, _ = env.reset(seed=10_000 + episode)
        done, ret = False, 0.0
        while not done:
            action, _ = agent.predict(obs, deterministic=True)
            obs, r, terminated, truncated, _ = env.step(action)
            ret += r
            done = terminated or truncated
        returns.append(ret)
    print(f"{args.context}: true return {np.mean(returns):.1f} ± {np.std(returns):.1f} over 5 episodes")


if __name__ == "__main__":
    main()
