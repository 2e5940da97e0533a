"""Times Stable-Baselines3 SAC at the paper's sizes on HalfCheetah-v5 ([256, 256], batch 1024,
one gradient step per env step): env steps (= updates) per second after learning_starts, on
--threads torch threads. Prints one JSON line. Used by scripts/sac-vs-sb3.sh."""

import argparse
import json
import time

import gymnasium as gym
import torch
from stable_baselines3 import SAC


def main():
    p = argparse.ArgumentParser()
    p.add_argument("--steps", type=int, default=600, help="timed env steps (= updates)")
    p.add_argument("--threads", type=int, default=2)
    args = p.parse_args()
    torch.set_num_threads(args.threads)
    env = gym.make("HalfCheetah-v5")
    starts = 1024
    model = SAC(
        "MlpPolicy",
        env,
        policy_kwargs=dict(net_arch=[256, 256]),
        batch_size=1024,
        learning_starts=starts,
        train_freq=1,
        gradient_steps=1,
        buffer_size=100_000,
        device="cpu",
        seed=0,
        verbose=0,
    )
    # fill the replay and warm up (allocations, first updates)
    model.learn(total_timesteps=starts + 100)
    t0 = time.perf_counter()
    model.learn(total_timesteps=args.steps, reset_num_timesteps=False)
    dt = time.perf_counter() - t0
    print(json.dumps({
        "impl": "stable-baselines3 " + __import__("stable_baselines3").__version__,
        "torch": torch.__version__,
        "threads": args.threads,
        "steps": args.steps,
        "seconds": dt,
        "updates_per_s": args.steps / dt,
        "ms_per_update": 1e3 * dt / args.steps,
    }))


if __name__ == "__main__":
    main()
