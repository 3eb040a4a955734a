"""oswm.weights: the format from Python, against the engine's loader."""

import numpy as np
import pytest

import oswm
import oswm.weights
from conftest import FIXTURES


def test_layout_and_metadata_are_the_files():
    path = FIXTURES / "tiny-delta.safetensors"
    tensors, meta = oswm.weights.read(path)
    config = oswm.Model.load(path).config
    layout = oswm.weights.tensor_layout(config)
    assert {n for n, _ in layout} == set(tensors) and len(layout) == len(tensors)
    assert all(tensors[n].shape == shape for n, shape in layout)
    assert oswm.weights.metadata(config) == {k: v for k, v in meta.items() if k.startswith("oswm.")}


def test_saved_weights_load_and_predict_the_same(tmp_path, fixture_context, fixture_queries):
    src = FIXTURES / "tiny.safetensors"
    tensors, meta = oswm.weights.read(src)
    out = tmp_path / "copy.safetensors"
    oswm.weights.save(out, tensors, oswm.weights.metadata(oswm.Model.load(src).config))
    a = oswm.Context(oswm.Model.load(src), *fixture_context).predict(*fixture_queries)
    b = oswm.Context(oswm.Model.load(out), *fixture_context).predict(*fixture_queries)
    np.testing.assert_array_equal(a[0], b[0])
    np.testing.assert_array_equal(a[1], b[1])


def test_a_failed_save_leaves_the_old_file(tmp_path):
    out = tmp_path / "model.safetensors"
    out.write_bytes(b"old")
    with pytest.raises(TypeError):
        oswm.weights.save(out, {"w": object()}, {})
    assert out.read_bytes() == b"old"
    assert [p.name for p in tmp_path.iterdir()] == ["model.safetensors"]


def test_bad_configs_are_refused():
    config = oswm.Model.load(FIXTURES / "tiny.safetensors").config
    with pytest.raises(ValueError, match="divisible"):
        oswm.weights.tensor_layout({**config, "emsize": 18})
    with pytest.raises(ValueError, match="oswm.target"):
        oswm.weights.metadata({**config, "target": "velocity"})


def test_int8_weights_read_dequantised(tmp_path, fixture_context, fixture_queries):
    # The dequantised int8 tensors, saved as f32, are the int8 model's function: both
    # predict alike to float rounding (the int8 model's cache is f16, so not bit for bit).
    src = FIXTURES / "tiny-int8.safetensors"
    tensors, meta = oswm.weights.read(src)
    layout = oswm.weights.tensor_layout(oswm.Model.load(src).config)
    assert {n for n, _ in layout} == set(tensors), "scales are folded into their matrices"
    f32, _ = oswm.weights.read(FIXTURES / "tiny.safetensors")
    name = "transformer.layers.0.linear1.weight"
    step = np.abs(f32[name]).max(axis=1, keepdims=True) / 127
    assert np.all(np.abs(tensors[name] - f32[name]) <= 0.5 * step * (1 + 1e-5))
    out = tmp_path / "dequantised.safetensors"
    config = oswm.Model.load(src).config
    oswm.weights.save(out, tensors, oswm.weights.metadata(config))
    a = oswm.Context(oswm.Model.load(src), *fixture_context).predict(*fixture_queries)
    b = oswm.Context(oswm.Model.load(out), *fixture_context).predict(*fixture_queries)
    np.testing.assert_allclose(a[0], b[0], rtol=0, atol=1e-2)
    np.testing.assert_allclose(a[1], b[1], rtol=0, atol=1e-2)
