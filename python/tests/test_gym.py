"""oswm.gym: the learned environment under gymnasium's checker, the vector environment
against SyncVectorEnv over single ones, and context collection."""

import gymnasium
import numpy as np
import pytest
from gymnasium import spaces
from gymnasium.utils.env_checker import check_env

import oswm
from oswm.gym import WorldModelEnv, WorldModelVectorEnv, collect_context
from conftest import DEFAULT_MODEL, FIXTURES

BOX = spaces.Box(-np.inf, np.inf, shape=(3,), dtype=np.float32)
ACTION = spaces.Box(-2.0, 2.0, shape=(1,), dtype=np.float32)


def far(state) -> bool:
    """A termination rule that fires in the fixture's state range."""
    return bool(abs(state[0]) > 0.6)


@pytest.fixture(scope="module")
def tiny():
    return oswm.Model.load(FIXTURES / "tiny.safetensors")


@pytest.fixture(scope="module")
def cartpole_data():
    return collect_context(gymnasium.make("CartPole-v1"), n=300, seed=1)


def test_check_env_passes_continuous(tiny, fixture_context):
    env = WorldModelEnv(tiny, oswm.Context(tiny, *fixture_context), BOX, ACTION, termination=far, max_episode_steps=20)
    check_env(env, skip_render_check=True)


def test_check_env_passes_discrete_cartpole(cartpole_data):
    model = oswm.Model.load(DEFAULT_MODEL)
    real = gymnasium.make("CartPole-v1")
    env = WorldModelEnv(model, cartpole_data, real.observation_space, real.action_space, max_episode_steps=50)
    check_env(env, skip_render_check=True)
    obs, _ = env.reset(seed=3)
    assert real.observation_space.dtype == obs.dtype and obs.shape == (4,)
    # Episodes start where the context's did.
    starts = cartpole_data.states[cartpole_data.episode_starts]
    assert any(np.array_equal(obs, s) for s in starts)


def test_steps_are_the_engines_predictions(tiny, fixture_context):
    ctx = oswm.Context(tiny, *fixture_context)
    env = WorldModelEnv(tiny, ctx, BOX, ACTION)
    obs, _ = env.reset(seed=0)
    for a in [0.5, -1.0, 3.0]:
        want_ns, want_r = ctx.predict(obs, [min(a, 2.0)])  # out-of-bounds actions are clipped
        obs, r, term, trunc, _ = env.step(np.array([a], dtype=np.float32))
        np.testing.assert_array_equal(obs, want_ns)
        assert r == pytest.approx(want_r, abs=0) and not term and not trunc


def test_the_vector_env_equals_sync_vector_env(tiny, fixture_context):
    ctx = oswm.Context(tiny, *fixture_context)
    kwargs = dict(termination=far, max_episode_steps=7)
    n = 5
    vec = WorldModelVectorEnv(n, tiny, ctx, BOX, ACTION, **kwargs)
    sync = gymnasium.vector.SyncVectorEnv([lambda: WorldModelEnv(tiny, ctx, BOX, ACTION, **kwargs)] * n)
    obs_v, _ = vec.reset(seed=10)
    obs_s, _ = sync.reset(seed=10)
    np.testing.assert_array_equal(obs_v, obs_s)
    rng = np.random.default_rng(0)
    ends = 0
    for _ in range(40):
        actions = rng.uniform(-2, 2, size=(n, 1)).astype(np.float32)
        out_v = vec.step(actions)
        out_s = sync.step(actions)
        for got, want in zip(out_v[:4], out_s[:4]):
            np.testing.assert_allclose(got, want, rtol=0, atol=1e-6)
        ends += int(np.sum(out_v[2] | out_v[3]))
    assert ends > n  # autoresets happened, by termination and by truncation
    assert vec.observation_space.shape == (n, 3) and vec.action_space.shape == (n, 1)


def test_ensemble_env_reports_and_penalises_spread(tiny, fixture_context):
    ens = oswm.ContextEnsemble(tiny, *fixture_context, members=4, seed=1)
    plain = WorldModelEnv(tiny, ens, BOX, ACTION)
    penalised = WorldModelEnv(tiny, ens, BOX, ACTION, uncertainty_penalty=2.0)
    plain.reset(seed=2)
    penalised.reset(seed=2)
    _, r0, _, _, info = plain.step(np.array([0.3], dtype=np.float32))
    _, r1, _, _, info1 = penalised.step(np.array([0.3], dtype=np.float32))
    assert info["spread"] > 0 and info["spread"] == info1["spread"]
    assert r1 == pytest.approx(r0 - 2.0 * info["spread"], rel=1e-6)
    vec = WorldModelVectorEnv(3, tiny, ens, BOX, ACTION)
    vec.reset(seed=0)
    _, _, _, _, infos = vec.step(np.zeros((3, 1), dtype=np.float32))
    assert infos["spread"].shape == (3,) and infos["_spread"].all()


def test_collect_context_strategies(cartpole_data):
    d = cartpole_data
    assert d.states.shape == (300, 4) and d.actions.shape == (300, 1) and d.discrete == 2
    # Each row's next state is the next row's state unless an episode starts there.
    cont = ~d.episode_starts[1:]
    np.testing.assert_array_equal(d.next_states[:-1][cont], d.states[1:][cont])
    assert d.episode_starts[0] and d.episode_starts.sum() > 3
    env = gymnasium.make("CartPole-v1")
    rep = collect_context(env, n=30, strategy="repeat", seed=2)
    held = rep.actions[:6, 0]
    assert not rep.episode_starts[1:6].any()
    assert held[0] == held[1] == held[2] and held[3] == held[4] == held[5]
    left = collect_context(env, n=20, strategy="expert", policy=lambda obs: 0, seed=0)
    assert np.all(left.actions == 0)
    mix = collect_context(env, n=30, strategy="mixture", policy=lambda obs: 1, seed=0)
    assert np.all(mix.actions[20:] == 1)
    cut = collect_context(env, n=30, seed=0, max_episode_steps=5)
    assert cut.episode_starts[::5].all() and cut.episode_starts.sum() == 6
    past = collect_context(env, n=60, seed=0, max_episode_steps=5, steps_past_end=2)
    assert past.episode_starts[::7].all()


def test_bad_arguments_raise(tiny, fixture_context, cartpole_data):
    ctx = oswm.Context(tiny, *fixture_context)
    with pytest.raises(ValueError, match="state dims"):
        WorldModelEnv(tiny, ctx, spaces.Box(-1, 1, shape=(4,)), ACTION)
    with pytest.raises(ValueError, match="another model"):
        WorldModelEnv(oswm.Model.load(FIXTURES / "tiny-delta.safetensors"), ctx, BOX, ACTION)
    with pytest.raises(ValueError, match="ContextEnsemble"):
        WorldModelEnv(tiny, ctx, BOX, ACTION, uncertainty_penalty=1.0)
    with pytest.raises(ValueError, match="strategy"):
        collect_context(gymnasium.make("CartPole-v1"), strategy="expert")
    env = WorldModelEnv(tiny, ctx, BOX, ACTION)
    with pytest.raises(RuntimeError):
        env.step(np.zeros(1, dtype=np.float32))
    model = oswm.Model.load(DEFAULT_MODEL)
    real = gymnasium.make("CartPole-v1")
    disc = WorldModelEnv(model, cartpole_data, real.observation_space, real.action_space)
    disc.reset(seed=0)
    with pytest.raises(ValueError, match="outside"):
        disc.step(2)


def test_best_checkpoint_keeps_a_copy_not_the_live_parameters():
    from oswm.gym import BestCheckpoint

    # Parameters handed out live, as stable-baselines3's get_parameters() does: training
    # goes on changing the same arrays after they were offered.
    live = {"policy": {"w": np.zeros(3)}}
    best = BestCheckpoint()
    assert best.offer(10.0, 100, live)
    live["policy"]["w"] += 5.0
    assert not best.offer(9.0, 200, live)
    assert not best.offer(float("nan"), 300, live)
    assert best.step == 100 and best.score == 10.0
    np.testing.assert_array_equal(best.parameters["policy"]["w"], np.zeros(3))
    assert best.offer(11.0, 400, live)
    np.testing.assert_array_equal(best.parameters["policy"]["w"], np.full(3, 5.0))
