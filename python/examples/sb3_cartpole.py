"""stable-baselines3's PPO trained only inside OSWM, tested on the real CartPole-v0.

The protocol of `oswm solve CartPole-v0`: 1,000 uniformly random transitions of the real
environment as the context (each episode run 4 steps past its end, as the reference
collects them), PPO (stable-baselines3's defaults with n_steps=128) for 50,000 steps
inside the learned environment, whose episodes start at real resets and end by
CartPole's known termination rule or after 200 steps. Every `--eval-every` steps the
policy plays 10 deterministic real episodes; the best one is tested on 100.

Needs torch and stable-baselines3 (`pip install stable-baselines3`):

    python python/examples/sb3_cartpole.py --seed 0
"""

import argparse
import math
import time

import gymnasium
import numpy as np
from stable_baselines3 import PPO
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.evaluation import evaluate_policy
from stable_baselines3.common.monitor import Monitor

import oswm
from oswm.gym import BestCheckpoint, WorldModelEnv, collect_context

X_THRESHOLD = 2.4  # m, gymnasium's CartPole
THETA_THRESHOLD = 12 * 2 * math.pi / 360  # rad


def cartpole_terminated(state: np.ndarray) -> bool:
    """CartPole's rule: the cart leaves ±2.4 m or the pole tilts past ±12°."""
    x, theta = float(state[0]), float(state[2])
    return not (-X_THRESHOLD <= x <= X_THRESHOLD and -THETA_THRESHOLD <= theta <= THETA_THRESHOLD)


class BestOnReal(BaseCallback):
    """Evaluates on the real environment every `every` steps and keeps a copy of the best
    policy (`oswm.gym.BestCheckpoint`: `get_parameters()` hands back live tensors)."""

    def __init__(self, real: gymnasium.Env, every: int):
        super().__init__()
        self.real, self.every = real, every
        self.best = BestCheckpoint()

    def _on_step(self) -> bool:
        if self.num_timesteps % self.every == 0:
            mean, _ = evaluate_policy(self.model, self.real, n_eval_episodes=10, deterministic=True)
            self.best.offer(mean, self.num_timesteps, self.model.get_parameters())
        return True


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--model", default="models/default/model.safetensors")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--steps", type=int, default=50_000)
    ap.add_argument("--eval-every", type=int, default=100)
    args = ap.parse_args()

    model = oswm.Model.load(args.model)
    real = gymnasium.make("CartPole-v0")
    t0 = time.perf_counter()
    data = collect_context(real, n=1000, strategy="random", seed=args.seed, steps_past_end=4)
    context = oswm.Context(model, *data)
    encode_s = time.perf_counter() - t0

    resets = gymnasium.make("CartPole-v0")
    resets.reset(seed=args.seed)

    def real_reset(rng: np.random.Generator) -> np.ndarray:
        return resets.reset(seed=int(rng.integers(2**31)))[0]

    env = WorldModelEnv(
        model, context, real.observation_space, real.action_space,
        termination=cartpole_terminated, start_states=real_reset, max_episode_steps=200,
    )
    env.reset(seed=args.seed)
    eval_env = Monitor(gymnasium.make("CartPole-v0"))
    eval_env.reset(seed=args.seed + 1)
    agent = PPO("MlpPolicy", env, n_steps=128, seed=args.seed, device="cpu", verbose=0)
    callback = BestOnReal(eval_env, args.eval_every)
    t1 = time.perf_counter()
    agent.learn(total_timesteps=args.steps, callback=callback)
    train_s = time.perf_counter() - t1
    def test_return() -> float:
        """100 deterministic real episodes, the same start states on every call."""
        test_env = Monitor(gymnasium.make("CartPole-v0"))
        test_env.reset(seed=args.seed + 2)
        mean, _ = evaluate_policy(agent, test_env, n_eval_episodes=100, deterministic=True)
        return mean

    last = test_return()
    agent.set_parameters(callback.best.parameters)
    test = test_return()
    print(
        f"CartPole-v0 seed {args.seed}: best checkpoint at step {callback.best.step} "
        f"(evaluation {callback.best.score:.1f}); real return over 100 test episodes: "
        f"best {test:.1f}, last {last:.1f} "
        f"(context {encode_s:.1f} s, PPO with evaluations {train_s:.0f} s)"
    )


if __name__ == "__main__":
    main()
