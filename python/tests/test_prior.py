"""oswm.prior.sample against `oswm prior sample`."""

import numpy as np
import pytest

import oswm.prior
import oswm.weights


@pytest.mark.parametrize("seed,batch,target", [(0, 2, "next_state"), (11, 3, "delta")])
def test_sample_equals_the_cli_bit_for_bit(cli, tmp_path, seed, batch, target):
    out = tmp_path / "batch.safetensors"
    cli("prior", "sample", "--seed", str(seed), "--batch", str(batch), "--target", target, "--out", str(out))
    tensors, _ = oswm.weights.read(out)
    x, y = oswm.prior.sample(seed=seed, batch=batch, target=target)
    assert x.dtype == np.float32 and x.shape == tensors["x"].shape == (batch, 1001, 14)
    assert x.tobytes() == tensors["x"].tobytes() and y.tobytes() == tensors["y"].tobytes()


def test_a_toml_config_equals_the_cli_and_its_dict(cli, tmp_path):
    toml = tmp_path / "prior.toml"
    toml.write_text("seq_len = 50\nuse_momentum = false\n[momentum]\ndt = 0.02\n")
    out = tmp_path / "batch.safetensors"
    cli("prior", "sample", "--config", str(toml), "--seed", "5", "--batch", "2", "--out", str(out))
    tensors, _ = oswm.weights.read(out)
    x, y = oswm.prior.sample(config=toml, seed=5, batch=2)
    assert x.shape == (2, 50, 14)
    assert x.tobytes() == tensors["x"].tobytes() and y.tobytes() == tensors["y"].tobytes()
    as_dict = {"seq_len": 50, "use_momentum": False, "momentum": {"dt": 0.02}}
    x2, y2 = oswm.prior.sample(config=as_dict, seed=5, batch=2)
    assert x2.tobytes() == x.tobytes() and y2.tobytes() == y.tobytes()
    assert oswm.prior.load_config(toml)["momentum"]["dt"] == 0.02


def test_seeds_are_deterministic_and_distinct():
    a = oswm.prior.sample(seed=3, batch=2)
    b = oswm.prior.sample(seed=3, batch=2)
    c = oswm.prior.sample(seed=4, batch=2)
    assert a[0].tobytes() == b[0].tobytes()
    assert a[0].tobytes() != c[0].tobytes()


def test_default_config_round_trips():
    cfg = oswm.prior.default_config()
    assert cfg["seq_len"] == 1001 and cfg["max_state_dims"] == 11
    x, _ = oswm.prior.sample(config=cfg, seed=1, batch=1)
    assert x.tobytes() == oswm.prior.sample(seed=1, batch=1)[0].tobytes()


def test_bad_arguments_raise(tmp_path):
    with pytest.raises(ValueError, match="batch"):
        oswm.prior.sample(batch=0)
    with pytest.raises(ValueError, match="seed"):
        oswm.prior.sample(seed=-1)
    with pytest.raises(ValueError, match="target"):
        oswm.prior.sample(target="velocity")
    with pytest.raises(ValueError, match="unknown field"):
        oswm.prior.sample(config={"seq_lenn": 3})
    with pytest.raises(ValueError, match="seq_len"):
        oswm.prior.sample(config={"seq_len": 1})
    with pytest.raises(ValueError, match="batch"):
        oswm.prior.sample(batch=10**12)
    bad = tmp_path / "bad.toml"
    bad.write_text("seq_len = 'long'\n")
    with pytest.raises(ValueError, match="bad.toml"):
        oswm.prior.sample(config=bad)
    with pytest.raises(FileNotFoundError):
        oswm.prior.sample(config=tmp_path / "missing.toml")
    with pytest.raises(TypeError):
        oswm.prior.sample(config=3)
