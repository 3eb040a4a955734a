"""Records reference transitions from gymnasium for the Rust ports' tests.

Each output line holds a replay input ({"state", "action", "t"}: the internal state,
the action and the steps already taken) and what gymnasium returned for it
("observation", "next_state", "reward", "terminated", "truncated"). States come from
random rollouts, so they cover the states an agent visits, the termination boundaries and
the step limit.

    python3 -m venv /tmp/gym && /tmp/gym/bin/pip install gymnasium
    /tmp/gym/bin/python tools/gym_traces.py fixtures/gym
"""

import json
import sys

import gymnasium as gym
import numpy as np
from gymnasium.wrappers import TimeLimit


def time_limit(env):
    w = env
    while not isinstance(w, TimeLimit):
        w = w.env
    return w


def record(name, n, seed):
    env = gym.make(name)
    tl = time_limit(env)
    rng = np.random.default_rng(seed)
    obs, _ = env.reset(seed=seed)
    lines = []
    steps = 0
    while len(lines) < n:
        state = [float(v) for v in np.asarray(env.unwrapped.state, dtype=np.float64)]
        if name == "MountainCar-v0" and rng.uniform() < 0.15:
            # The goal region and the left wall, which random rollouts rarely reach.
            if rng.uniform() < 0.5:
                state = [float(rng.uniform(0.44, 0.6)), float(rng.uniform(-0.02, 0.07))]
            else:
                state = [float(rng.uniform(-1.2, -1.15)), float(rng.uniform(-0.07, 0.0))]
        if isinstance(env.action_space, gym.spaces.Discrete):
            action = int(rng.integers(env.action_space.n))
            act = action
        else:
            a = np.float32(rng.uniform(-2.5, 2.5))  # beyond the bounds too: clipping
            action = float(a)
            act = np.array([a], dtype=np.float32)
        t = int(rng.integers(0, 200)) if rng.uniform() < 0.3 else steps
        env.unwrapped.state = np.array(state, dtype=np.float64)
        if hasattr(env.unwrapped, "steps_beyond_terminated"):
            env.unwrapped.steps_beyond_terminated = None
        tl._elapsed_steps = t
        obs, reward, terminated, truncated, _ = env.step(act)
        lines.append(
            {
                "state": state,
                "action": action,
                "t": t,
                "observation": [float(v) for v in obs],
                "next_state": [float(v) for v in np.asarray(env.unwrapped.state, dtype=np.float64)],
                "reward": float(reward),
                "terminated": bool(terminated),
                "truncated": bool(truncated),
            }
        )
        steps = t + 1
        if terminated or truncated:
            env.reset(seed=int(rng.integers(1 << 31)))
            steps = 0
    return lines


def record_past_termination(episodes, extra, seed):
    """Whole CartPole-v0 episodes stepped `extra` steps past termination, as the
    reference's context collection does: gymnasium keeps integrating, and its reward
    drops to 0 after the first terminal step."""
    env = gym.make("CartPole-v0")
    rng = np.random.default_rng(seed)
    lines = []
    for e in range(episodes):
        env.reset(seed=seed + e)
        start = [float(v) for v in np.asarray(env.unwrapped.state, dtype=np.float64)]
        actions, observations, rewards, terminated, truncated = [], [], [], [], []
        past = None
        while past is None or past < extra:
            action = int(rng.integers(2))
            obs, reward, term, trunc, _ = env.step(action)
            actions.append(action)
            observations.append([float(v) for v in obs])
            rewards.append(float(reward))
            terminated.append(bool(term))
            truncated.append(bool(trunc))
            if past is not None:
                past += 1
            elif term or trunc:
                past = 0
        lines.append(
            {
                "start_state": start,
                "actions": actions,
                "observations": observations,
                "rewards": rewards,
                "terminated": terminated,
                "truncated": truncated,
            }
        )
    return lines


def main():
    out = sys.argv[1] if len(sys.argv) > 1 else "fixtures/gym"
    for i, name in enumerate(["CartPole-v0", "MountainCar-v0", "Pendulum-v1"]):
        with open(f"{out}/{name}.jsonl", "w") as f:
            for line in record(name, 600, 100 + i):
                f.write(json.dumps(line) + "\n")
    with open(f"{out}/CartPole-v0-past-termination.jsonl", "w") as f:
        for line in record_past_termination(20, 4, 200):
            f.write(json.dumps(line) + "\n")
    print(f"gymnasium {gym.__version__}, numpy {np.__version__}")


if __name__ == "__main__":
    main()
