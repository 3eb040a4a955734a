"""oswm.Model, oswm.Context and oswm.ContextEnsemble against the Rust CLI and the
golden fixtures."""

import io
import threading
import time

import numpy as np
import pytest

import oswm
from conftest import DEFAULT_MODEL, FIXTURES, load_csv


@pytest.mark.parametrize("name", ["tiny", "tiny-delta", "tiny-f16", "tiny-int8"])
def test_predictions_equal_the_cli(cli, name, fixture_context, fixture_queries):
    model_path = FIXTURES / f"{name}.safetensors"
    out = cli(
        "predict", "--model", str(model_path),
        "--context", str(FIXTURES / "context.csv"),
        "--queries", str(FIXTURES / "queries.csv"),
    )
    want = np.loadtxt(io.StringIO(out), delimiter=",", skiprows=1, dtype=np.float32)
    ctx = oswm.Context(oswm.Model.load(model_path), *fixture_context)
    ns, r = ctx.predict(*fixture_queries)
    assert ns.dtype == np.float32 and ns.shape == (len(want), 3) and r.shape == (len(want),)
    np.testing.assert_allclose(ns, want[:, :3], rtol=0, atol=1e-6)
    np.testing.assert_allclose(r, want[:, 3], rtol=0, atol=1e-6)


@pytest.mark.parametrize("baseline", ["none", "linear", "quadratic", "auto"])
def test_a_baseline_predicts_what_the_cli_predicts_with_it(cli, baseline, fixture_context, fixture_queries):
    model_path = FIXTURES / "tiny.safetensors"
    out = cli(
        "predict", "--baseline", baseline, "--model", str(model_path),
        "--context", str(FIXTURES / "context.csv"),
        "--queries", str(FIXTURES / "queries.csv"),
    )
    want = np.loadtxt(io.StringIO(out), delimiter=",", skiprows=1, dtype=np.float32)
    model = oswm.Model.load(model_path)
    assert model.config["baseline"] == "none"
    ctx = oswm.Context(model, *fixture_context, baseline=baseline)
    assert set(ctx.baseline.split(",")) <= {"none", "linear", "quadratic"}
    if baseline != "auto":
        assert ctx.baseline == baseline
    ns, r = ctx.predict(*fixture_queries)
    np.testing.assert_allclose(ns, want[:, :3], rtol=0, atol=1e-6)
    np.testing.assert_allclose(r, want[:, 3], rtol=0, atol=1e-6)
    ens = oswm.ContextEnsemble(model, *fixture_context, members=1, resample="split", baseline=baseline)
    np.testing.assert_allclose(ens.predict(*fixture_queries).next_states, ns, rtol=0, atol=1e-6)


def test_an_unknown_baseline_raises(fixture_context):
    model = oswm.Model.load(FIXTURES / "tiny.safetensors")
    with pytest.raises(ValueError, match="baseline"):
        oswm.Context(model, *fixture_context, baseline="cubic")
    with pytest.raises(ValueError, match="baseline"):
        oswm.ContextEnsemble(model, *fixture_context, baseline="Linear")


@pytest.mark.parametrize("name,golden", [("tiny", "expected"), ("tiny-delta", "expected-delta")])
def test_predictions_equal_the_independent_golden_outputs(name, golden, fixture_context, fixture_queries):
    # expected*.csv hold the trainer's forward (oswm-train), the model's second
    # implementation beside the engine.
    want = load_csv(FIXTURES / f"{golden}.csv")
    ctx = oswm.Context(oswm.Model.load(FIXTURES / f"{name}.safetensors"), *fixture_context)
    ns, r = ctx.predict(*fixture_queries)
    np.testing.assert_allclose(ns, want[:, :3], rtol=0, atol=1e-5)
    np.testing.assert_allclose(r, want[:, 3], rtol=0, atol=1e-5)


def test_single_queries_equal_the_batch(fixture_context, fixture_queries):
    ctx = oswm.Context(oswm.Model.load(FIXTURES / "tiny.safetensors"), *fixture_context)
    s, a = fixture_queries
    ns, r = ctx.predict(s, a)
    for i in range(len(s)):
        one_ns, one_r = ctx.predict(s[i], a[i])
        assert one_ns.shape == (3,) and isinstance(one_r, float)
        np.testing.assert_allclose(one_ns, ns[i], rtol=0, atol=1e-6)
        assert abs(one_r - r[i]) <= 1e-6


def test_float64_and_lists_are_converted(fixture_context, fixture_queries):
    model = oswm.Model.load(FIXTURES / "tiny.safetensors")
    ctx32 = oswm.Context(model, *fixture_context)
    ctx64 = oswm.Context(model, *(np.asarray(v, dtype=np.float64) for v in fixture_context))
    s, a = fixture_queries
    np.testing.assert_array_equal(ctx32.predict(s, a)[0], ctx64.predict(s.astype(np.float64), a.tolist())[0])


def test_model_from_bytes_and_config():
    data = (FIXTURES / "tiny-delta.safetensors").read_bytes()
    m = oswm.Model.from_bytes(data)
    c = m.config
    assert c["target"] == "delta" and c["emsize"] == 16 and c["nlayers"] == 2
    assert c["layer_norm_eps"] == 1e-5 and c["encoder"]["activation"] == "gelu"
    assert m.parameter_count == 6344
    assert oswm.Model.load(FIXTURES / "tiny-delta.safetensors").fingerprint == m.fingerprint
    assert oswm.Model.load(FIXTURES / "tiny.safetensors").fingerprint != m.fingerprint
    assert oswm.Model.load(FIXTURES / "tiny-f16.safetensors").cache_dtype == "float16"
    int8 = oswm.Model.load(FIXTURES / "tiny-int8.safetensors")
    assert (int8.weight_dtype, int8.cache_dtype) == ("int8", "float16")
    assert oswm.Model.load(FIXTURES / "tiny.safetensors").weight_dtype == "float32"


def test_a_one_member_split_ensemble_is_the_context(fixture_context, fixture_queries):
    # The model has no positional encoding: a shuffled context predicts what the
    # context predicts, so the only member of a disjoint split equals the plain context.
    model = oswm.Model.load(FIXTURES / "tiny.safetensors")
    ctx = oswm.Context(model, *fixture_context)
    ens = oswm.ContextEnsemble(model, *fixture_context, members=1, resample="split", seed=4)
    p = ens.predict(*fixture_queries)
    ns, r = ctx.predict(*fixture_queries)
    np.testing.assert_allclose(p.next_states, ns, rtol=0, atol=1e-5)
    np.testing.assert_allclose(p.rewards, r, rtol=0, atol=1e-5)
    assert np.all(p.next_state_std == 0) and np.all(p.spread == 0)


def test_ensemble_spread_and_determinism(fixture_context, fixture_queries):
    model = oswm.Model.load(FIXTURES / "tiny.safetensors")
    a = oswm.ContextEnsemble(model, *fixture_context, members=4, seed=7).predict(*fixture_queries)
    b = oswm.ContextEnsemble(model, *fixture_context, members=4, seed=7).predict(*fixture_queries)
    c = oswm.ContextEnsemble(model, *fixture_context, members=4, seed=8).predict(*fixture_queries)
    for x, y in zip(a, b):
        np.testing.assert_array_equal(x, y)
    assert not np.array_equal(a.next_states, c.next_states)
    assert np.all(a.next_state_std > 0) and np.all(a.spread > 0)
    # The spread is the largest std in units of each output's sample std over the context.
    _, _, ns, r = fixture_context
    scale = np.concatenate([ns.std(axis=0, ddof=1), [r.std(ddof=1)]])
    stds = np.concatenate([a.next_state_std, a.reward_std[:, None]], axis=1)
    np.testing.assert_allclose(a.spread, (stds / scale).max(axis=1), rtol=1e-4)


def test_bad_inputs_raise_clear_exceptions(tmp_path, fixture_context, fixture_queries):
    model = oswm.Model.load(FIXTURES / "tiny.safetensors")
    s, a, ns, r = fixture_context
    with pytest.raises(FileNotFoundError):
        oswm.Model.load(tmp_path / "missing.safetensors")
    bad = tmp_path / "bad.safetensors"
    bad.write_bytes(b"\x10\x00\x00\x00\x00\x00\x00\x00{}")
    with pytest.raises(ValueError, match="bad.safetensors"):
        oswm.Model.load(bad)
    with pytest.raises(TypeError):
        oswm.Model.from_bytes("not bytes")
    with pytest.raises(ValueError, match=r"next_states: expected shape \(64, 3\)"):
        oswm.Context(model, s, a, ns[:, :2], r)
    with pytest.raises(ValueError, match=r"rewards: expected shape \(64,\)"):
        oswm.Context(model, s, a, ns, r[:10])
    with pytest.raises(TypeError, match="dtype"):
        oswm.Context(model, s.astype(str), a, ns, r)
    nan = ns.copy()
    nan[5, 1] = np.nan
    with pytest.raises(ValueError, match="transition 5"):
        oswm.Context(model, s, a, nan, r)
    with pytest.raises(ValueError, match="at least"):
        oswm.Context(model, s[:1], a[:1], ns[:1], r[:1])
    with pytest.raises(ValueError, match="discrete"):
        oswm.Context(model, s, a, ns, r, discrete=0)
    with pytest.raises(ValueError):
        oswm.Context(model, s, np.full_like(a, 0.5), ns, r, discrete=2)
    ctx = oswm.Context(model, *fixture_context)
    qs, qa = fixture_queries
    with pytest.raises(ValueError, match=r"states: expected shape \(3,\) or \(b, 3\)"):
        ctx.predict(qs[:, :2], qa)
    with pytest.raises(ValueError, match=r"actions: expected shape \(8, 1\)"):
        ctx.predict(qs[:8], qa[:7])
    inf = qs.copy()
    inf[2, 0] = np.inf
    with pytest.raises(ValueError, match="row 2"):
        ctx.predict(inf, qa)
    with pytest.raises(ValueError, match="members"):
        oswm.ContextEnsemble(model, *fixture_context, members=0)
    with pytest.raises(ValueError, match="resample"):
        oswm.ContextEnsemble(model, *fixture_context, resample="jackknife")


def test_the_gil_is_released_while_the_engine_encodes():
    # While a worker thread is inside the engine, the main thread keeps running Python
    # (it sleeps 1 ms a round and counts the rounds in which the worker is inside). With
    # the GIL held, the main thread could run only between the worker's calls.
    model = oswm.Model.load(DEFAULT_MODEL)
    rng = np.random.default_rng(0)
    n = 2000
    s = rng.normal(size=(n, 4))
    args = (s, rng.integers(0, 2, size=n), s + 0.1 * rng.normal(size=(n, 4)), np.ones(n))
    state = {"inside": False, "done": False}

    def work():
        for _ in range(3):
            state["inside"] = True
            oswm.Context(model, *args, discrete=2)
            state["inside"] = False
        state["done"] = True

    worker = threading.Thread(target=work)
    worker.start()
    rounds = 0
    while not state["done"]:
        rounds += state["inside"]
        time.sleep(0.001)
    worker.join()
    assert rounds >= 20, f"the main thread ran {rounds} rounds while the engine encoded"
