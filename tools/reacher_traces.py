"""Records Reacher-v4 episodes from gymnasium[mujoco] for the Rust port's tests.

Two copies of the environment run in lockstep. The first plays whole 50-step episodes
undisturbed; the second is put, before every step, into the first one's state with
`set_state(qpos, qvel)` (which runs `mj_forward`, as `oswm env replay` does) and then
stepped with the same action. Each output line is a replay input ({"state", "action",
"t"}: qpos then qvel, the action, the steps taken) with what the second copy returned
("observation", "next_state", "reward", "terminated", "truncated") and the reward of
the undisturbed episode ("episode_reward"). The two rewards differ because gymnasium
measures the fingertip from MuJoCo's kinematics of the last evaluated stage of the
previous step, which `set_state` refreshes.

Actions are float32 (as a policy's are), uniform in [-1.5, 1.5] so that the control
range clamps some, or for some episodes held at one sign on the elbow so that it runs
into its joint limit. A second file, `Reacher-v4-edges.jsonl`, holds single replay steps
from states no episode reaches: the target moving into its slide limits, the elbow past
its limit at speed.

    python3 -m venv /tmp/gym && /tmp/gym/bin/pip install "gymnasium[mujoco]"
    /tmp/gym/bin/python tools/reacher_traces.py fixtures/gym
"""

import json
import sys

import gymnasium as gym
import mujoco
import numpy as np


def floats(x):
    return [float(v) for v in np.asarray(x, dtype=np.float64).ravel()]


def replay_line(qpos, qvel, act, t, env, step):
    """A replay input (state, action, steps taken) with what `env` returned for it."""
    obs, rew, term, trunc = step
    return {
        "state": floats(qpos) + floats(qvel),
        "action": floats(act),
        "t": t,
        "observation": floats(obs),
        "next_state": floats(env.data.qpos) + floats(env.data.qvel),
        "reward": float(rew),
        "terminated": bool(term),
        "truncated": bool(trunc),
    }


def time_limit(env):
    w = env
    while not isinstance(w, gym.wrappers.TimeLimit):
        w = w.env
    return w


def record(episodes, seed):
    a_env = gym.make("Reacher-v4")
    b_env = gym.make("Reacher-v4")
    rng = np.random.default_rng(seed)
    lines = []
    for e in range(episodes):
        a_env.reset(seed=seed * 1000 + e)
        b_env.reset(seed=0)
        a, b = a_env.unwrapped, b_env.unwrapped
        push = e % 3 == 2
        for t in range(50):
            qpos, qvel = a.data.qpos.copy(), a.data.qvel.copy()
            act = rng.uniform(-1.5, 1.5, size=2).astype(np.float32)
            if push:
                act[1] = np.float32(abs(act[1]) * (1 if e % 2 else -1))
            obs_a, rew_a, term_a, trunc_a, _ = a_env.step(act)
            b.set_state(qpos, qvel)
            time_limit(b_env)._elapsed_steps = t
            obs_b, rew_b, term_b, trunc_b, _ = b_env.step(act)
            assert np.allclose(obs_a, obs_b, rtol=0, atol=1e-9), (e, t)
            assert (term_a, trunc_a) == (term_b, trunc_b)
            line = replay_line(qpos, qvel, act, t, b, (obs_b, rew_b, term_b, trunc_b))
            line["episode_reward"] = float(rew_a)
            lines.append(line)
    return lines


def edges(n, seed):
    """Replay lines from states that episodes do not reach: a moving target that runs
    into its own limits at +-0.27, and an elbow beyond its limit at speed."""
    env = gym.make("Reacher-v4")
    env.reset(seed=seed)
    u = env.unwrapped
    rng = np.random.default_rng(seed)
    lines = []
    for i in range(n):
        qpos = np.concatenate([rng.uniform(-np.pi, np.pi, 1), rng.uniform(-3.3, 3.3, 1),
                               rng.uniform(-0.3, 0.3, 2)])
        qvel = np.concatenate([rng.uniform(-20, 20, 2), rng.uniform(-5, 5, 2)])
        act = rng.uniform(-1.2, 1.2, size=2).astype(np.float32)
        u.set_state(qpos, qvel)
        time_limit(env)._elapsed_steps = int(rng.integers(0, 50))
        t = time_limit(env)._elapsed_steps
        obs, rew, term, trunc, _ = env.step(act)
        lines.append(replay_line(qpos, qvel, act, t, u, (obs, rew, term, trunc)))
    return lines


def main():
    out = sys.argv[1] if len(sys.argv) > 1 else "fixtures/gym"
    for name, lines in [("Reacher-v4", record(9, 7)), ("Reacher-v4-edges", edges(200, 8))]:
        with open(f"{out}/{name}.jsonl", "w") as f:
            for line in lines:
                f.write(json.dumps(line) + "\n")
    print(f"gymnasium {gym.__version__}, mujoco {mujoco.__version__}, numpy {np.__version__}")


if __name__ == "__main__":
    main()
