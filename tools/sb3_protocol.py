"""stable-baselines3's own PPO under Table 1's protocol, for the "PPO (real env)" column.

The same protocol as `oswm experiment table1` runs for its real-environment PPO: SB3 2.x
defaults but n_steps (128, as the reference code), evaluation every 100 steps over 10
deterministic episodes, the best checkpoint per seed tested on 100 deterministic
episodes, mean and (sample) std over seeds, as table1. It checks oswm-rl's PPO against the implementation
the paper used: the two draw different random numbers, so they agree in distribution,
not run for run.

    python3 -m venv /tmp/sb3 && /tmp/sb3/bin/pip install stable-baselines3 "gymnasium[mujoco]"
    /tmp/sb3/bin/python tools/sb3_protocol.py Pendulum-v1 0,1,2 results/sb3-ppo
"""

import json
import os
import sys
import tempfile

import gymnasium as gym
import numpy as np
import stable_baselines3
import torch
from stable_baselines3 import PPO
from stable_baselines3.common.callbacks import EvalCallback
from stable_baselines3.common.evaluation import evaluate_policy
from stable_baselines3.common.monitor import Monitor


class ActionRepeat(gym.Wrapper):
    """Each action held `k` steps, rewards summed, stopping at the episode's end (as
    oswm_env::ActionRepeat; the paper trains MountainCar with k = 5)."""

    def __init__(self, env, k):
        super().__init__(env)
        self.k = k

    def step(self, action):
        total = 0.0
        for _ in range(self.k):
            obs, reward, terminated, truncated, info = self.env.step(action)
            total += float(reward)
            if terminated or truncated:
                break
        return obs, total, terminated, truncated, info


def make(env_name):
    env = gym.make(env_name)
    return ActionRepeat(env, 5) if env_name == "MountainCar-v0" else env


def run(env_name, seed, steps, n_steps):
    torch.set_num_threads(1)
    model = PPO("MlpPolicy", make(env_name), n_steps=n_steps, seed=seed, verbose=0)
    with tempfile.TemporaryDirectory() as tmp:
        callback = EvalCallback(
            Monitor(make(env_name)),
            best_model_save_path=tmp,
            eval_freq=100,
            n_eval_episodes=10,
            deterministic=True,
            verbose=0,
        )
        model.learn(total_timesteps=steps, callback=callback)
        best = PPO.load(os.path.join(tmp, "best_model"))
    test_env = Monitor(make(env_name))
    test_env.reset(seed=seed + 1000)
    mean, _ = evaluate_policy(best, test_env, n_eval_episodes=100, deterministic=True)
    return float(mean), float(callback.best_mean_reward)


def main():
    env_name = sys.argv[1]
    seeds = [int(s) for s in sys.argv[2].split(",")]
    out = sys.argv[3]
    default_steps = 200_000 if env_name == "MountainCar-v0" else 50_000
    steps = int(sys.argv[4]) if len(sys.argv) > 4 else default_steps
    n_steps = int(sys.argv[5]) if len(sys.argv) > 5 else 128
    os.makedirs(out, exist_ok=True)
    runs = []
    for seed in seeds:
        test, best_eval = run(env_name, seed, steps, n_steps)
        print(f"{env_name} seed {seed}: best evaluation {best_eval:.1f}, test {test:.1f}", flush=True)
        runs.append({"seed": seed, "test_return": test, "best_eval": best_eval})
    tests = np.array([r["test_return"] for r in runs])
    result = {
        "env": env_name,
        "steps": steps,
        "n_steps": n_steps,
        "runs": runs,
        "mean": float(tests.mean()),
        "std": float(tests.std(ddof=1)) if len(tests) > 1 else 0.0,
        "stable_baselines3": stable_baselines3.__version__,
        "gymnasium": gym.__version__,
        "torch": torch.__version__,
    }
    path = os.path.join(out, f"{env_name}.json")
    with open(path + ".tmp", "w") as f:
        json.dump(result, f, indent=1)
    os.replace(path + ".tmp", path)
    print(f"{env_name}: {result['mean']:.1f} ± {result['std']:.1f} over seeds {seeds}")


if __name__ == "__main__":
    main()
