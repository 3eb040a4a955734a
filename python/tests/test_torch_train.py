"""The PyTorch model and trainer (oswm.torch_train) against the engine and the Rust
trainer. Needs torch, which CI does not install: run by hand where it is
(`pip install torch`, then `python -m pytest python/tests/test_torch_train.py`)."""

import csv
import io

import numpy as np
import pytest

torch = pytest.importorskip("torch")

import oswm  # noqa: E402
from oswm import torch_train  # noqa: E402
from conftest import FIXTURES, ROOT  # noqa: E402

TINY_TRAIN = ROOT / "python" / "tests" / "data" / "tiny-train.toml"


def fixture_predictions(model, fixture_context, fixture_queries):
    return torch_train.predict_with_context(model, fixture_context, *fixture_queries)


@pytest.mark.parametrize("name,atol", [("tiny", 1e-6), ("tiny-delta", 1e-6), ("tiny-f16", 1e-5)])
def test_the_torch_model_predicts_what_the_cli_predicts(cli, name, atol, fixture_context, fixture_queries):
    path = FIXTURES / f"{name}.safetensors"
    out = cli("predict", "--model", str(path), "--context", str(FIXTURES / "context.csv"),
              "--queries", str(FIXTURES / "queries.csv"))
    want = np.loadtxt(io.StringIO(out), delimiter=",", skiprows=1, dtype=np.float32)
    ns, r = fixture_predictions(torch_train.load(str(path)), fixture_context, fixture_queries)
    np.testing.assert_allclose(ns, want[:, :3], rtol=0, atol=atol)
    np.testing.assert_allclose(r, want[:, 3], rtol=0, atol=atol)


def read_history(path):
    with open(path) as f:
        return list(csv.DictReader(f))


@pytest.fixture(scope="module")
def runs(tmp_path_factory, cli):
    """The tiny configuration trained by both trainers from the same initial weights."""
    base = tmp_path_factory.mktemp("runs")
    rust, torch_run = base / "rust", base / "torch"
    cli("train", "--config", str(TINY_TRAIN), "--out", str(rust))
    torch.set_num_threads(1)
    torch_train.train(str(TINY_TRAIN), str(torch_run), device="cpu", log=lambda *_: None)
    return rust, torch_run


def test_an_exported_model_and_oswm_predict_agree(runs, cli, tmp_path):
    _, run = runs
    path = run / "model.safetensors"
    ctx = tmp_path / "context.csv"
    queries = tmp_path / "queries.csv"
    rng = np.random.default_rng(0)
    s = rng.normal(size=(300, 3)).astype(np.float32)
    a = rng.uniform(-1, 1, size=(300, 1)).astype(np.float32)
    ns = (0.9 * s + 0.1 * a).astype(np.float32)
    r = -np.abs(ns[:, 0]).astype(np.float32)
    header = "s0,s1,s2,a0,ns0,ns1,ns2,r"
    np.savetxt(ctx, np.column_stack([s, a, ns, r]), delimiter=",", header=header, comments="", fmt="%.9g")
    np.savetxt(queries, np.column_stack([s[:20] + 0.05, a[:20]]), delimiter=",", header="s0,s1,s2,a0",
               comments="", fmt="%.9g")
    out = cli("predict", "--model", str(path), "--context", str(ctx), "--queries", str(queries))
    want = np.loadtxt(io.StringIO(out), delimiter=",", skiprows=1, dtype=np.float32)
    got_ns, got_r = torch_train.predict_with_context(
        torch_train.load(str(path)), (s, a, ns, r), s[:20] + 0.05, a[:20])
    np.testing.assert_allclose(got_ns, want[:, :3], rtol=0, atol=1e-5)
    np.testing.assert_allclose(got_r, want[:, 3], rtol=0, atol=1e-5)


def test_the_torch_trainer_follows_the_rust_trainer(runs):
    rust, run = runs
    a, b = read_history(rust / "loss.csv"), read_history(run / "loss.csv")
    assert [h["step"] for h in a] == [h["step"] for h in b] and len(a) == 40
    for x, y in zip(a, b):
        assert float(x["lr"]) == pytest.approx(float(y["lr"]), rel=1e-6)
    train_a = np.array([float(h["train_loss"]) for h in a])
    train_b = np.array([float(h["train_loss"]) for h in b])
    # Same initial weights, batches, eval positions and schedule: only rounding differs.
    np.testing.assert_allclose(train_b, train_a, rtol=2e-3)
    val_a = [float(h["val_loss"]) for h in a if h["val_loss"]]
    val_b = [float(h["val_loss"]) for h in b if h["val_loss"]]
    np.testing.assert_allclose(val_b, val_a, rtol=2e-3)
    assert val_b[-1] < val_b[0]


def test_resume_continues_the_run_exactly(tmp_path, runs):
    _, whole = runs
    torch.set_num_threads(1)
    run = tmp_path / "resumed"
    torch_train.train(str(TINY_TRAIN), str(run), device="cpu", max_steps=20, log=lambda *_: None)
    with pytest.raises(FileExistsError):
        torch_train.train(str(TINY_TRAIN), str(run), device="cpu", log=lambda *_: None)
    torch_train.train(str(TINY_TRAIN), str(run), device="cpu", resume=True, log=lambda *_: None)
    assert read_history(run / "loss.csv") == read_history(whole / "loss.csv")
    assert (run / "model.safetensors").read_bytes() == (whole / "model.safetensors").read_bytes()


def test_export_round_trips(tmp_path, fixture_context, fixture_queries):
    model = torch_train.load(str(FIXTURES / "tiny-delta.safetensors"))
    out = tmp_path / "copy.safetensors"
    torch_train.export(model, str(out))
    a = oswm.Context(oswm.Model.load(FIXTURES / "tiny-delta.safetensors"), *fixture_context).predict(*fixture_queries)
    b = oswm.Context(oswm.Model.load(out), *fixture_context).predict(*fixture_queries)
    np.testing.assert_array_equal(a[0], b[0])
    assert oswm.Model.load(out).config == oswm.Model.load(FIXTURES / "tiny-delta.safetensors").config


def test_two_ranks_train_as_one(tmp_path, runs):
    # DistributedDataParallel over two CPU processes (gloo): each rank trains on half of
    # every batch, and the run equals the single-process one up to rounding.
    import os
    import subprocess
    import sys

    _, single = runs
    out = tmp_path / "ddp"
    env = dict(os.environ, OMP_NUM_THREADS="1")
    subprocess.run(
        [sys.executable, "-m", "torch.distributed.run", "--nproc_per_node", "2", "-m", "oswm.torch_train",
         "--config", str(TINY_TRAIN), "--out", str(out), "--device", "cpu"],
        check=True, env=env, capture_output=True,
    )
    a, b = read_history(single / "loss.csv"), read_history(out / "loss.csv")
    for x, y in zip(a, b):
        for k in ("train_loss", "grad_norm"):
            assert float(y[k]) == pytest.approx(float(x[k]), rel=1e-4)
