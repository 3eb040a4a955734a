"""An OSWM forward written from docs/design.md §2 and §3 in numpy (float64), sharing no code
with the engine or the trainer: it reads a model file, a context CSV and a queries CSV
and writes the predictions, so the golden fixtures check both Rust implementations
against a third one.

    python tools/numpy_forward.py MODEL CONTEXT.csv QUERIES.csv OUT.csv

The fixtures `fixtures/expected-numpy.csv` and `fixtures/expected-numpy-delta.csv` are

    python tools/numpy_forward.py fixtures/tiny.safetensors fixtures/context.csv fixtures/queries.csv fixtures/expected-numpy.csv
    python tools/numpy_forward.py fixtures/tiny-delta.safetensors fixtures/context.csv fixtures/queries.csv fixtures/expected-numpy-delta.csv

Needs numpy only. Float weights only (F32, F16, BF16).
"""

import json
import math
import struct
import sys

import numpy as np


def read_model(path):
    """Tensors (float64) and metadata of a safetensors file, parsed by hand."""
    data = open(path, "rb").read()
    (n,) = struct.unpack("<Q", data[:8])
    header = json.loads(data[8 : 8 + n])
    meta = header.pop("__metadata__", {})
    body = data[8 + n :]
    tensors = {}
    for name, spec in header.items():
        start, end = spec["data_offsets"]
        raw = body[start:end]
        if spec["dtype"] == "F32":
            arr = np.frombuffer(raw, "<f4")
        elif spec["dtype"] == "F16":
            arr = np.frombuffer(raw, "<f2")
        elif spec["dtype"] == "BF16":
            arr = (np.frombuffer(raw, "<u2").astype(np.uint32) << 16).view("<f4")
        else:
            raise ValueError(f"{name}: dtype {spec['dtype']} is not handled here")
        tensors[name] = arr.astype(np.float64).reshape(spec["shape"])
    return tensors, meta


def read_csv(path):
    rows = [line.strip().split(",") for line in open(path) if line.strip()]
    return rows[0], np.array([[float(v) for v in r] for r in rows[1:]], dtype=np.float64)


_erf = np.vectorize(math.erf)


def gelu(v):
    return 0.5 * v * (1.0 + _erf(v / math.sqrt(2.0)))


def sigmoid(v):
    return 1.0 / (1.0 + np.exp(-v))


ACTIVATIONS = {"gelu": gelu, "sigmoid": sigmoid, "tanh": np.tanh, "relu": lambda v: np.maximum(v, 0.0)}


def linear(t, name, v, bias):
    out = v @ t[f"{name}.weight"].T
    return out + t[f"{name}.bias"] if bias else out


def branch(t, prefix, v, depth, act, bias, residual):
    """r = L_in(v); h = act(r); depth times h = act(L(h)) (+ r); L_out(h)."""
    r = linear(t, f"{prefix}.input", v, bias)
    h = act(r)
    for k in range(depth):
        h = act(linear(t, f"{prefix}.hidden.{k}", h, bias)) + (r if residual else 0.0)
    return linear(t, f"{prefix}.output", h, bias)


def stats(rows):
    """Per-feature mean and unbiased std; a std of at most 4 f32 epsilons of the column's
    largest magnitude counts as 0."""
    mean = rows.mean(axis=0)
    std = rows.std(axis=0, ddof=1)
    std[std <= 4 * np.finfo(np.float32).eps * np.abs(rows).max(axis=0)] = 0.0
    return mean, std


def normalise(v, mean, std):
    safe = np.where(std == 0.0, 1.0, std)
    return np.where(std == 0.0, 0.0, (v - mean) / safe)


def layer_norm(v, w, b, eps):
    mu = v.mean(axis=-1, keepdims=True)
    var = ((v - mu) ** 2).mean(axis=-1, keepdims=True)
    return (v - mu) / np.sqrt(var + eps) * w + b


def forward(model_path, context_path, queries_path):
    t, meta = read_model(model_path)
    ds_max, da_max = int(meta["oswm.max_state_dims"]), int(meta["oswm.max_action_dims"])
    e, heads, layers = int(meta["oswm.emsize"]), int(meta["oswm.nhead"]), int(meta["oswm.nlayers"])
    eps = float(meta["oswm.layer_norm_eps"])
    delta = meta.get("oswm.target", "next_state") == "delta"
    cfg = {
        p: (
            int(meta[f"oswm.{p}_depth"]),
            ACTIVATIONS[meta[f"oswm.{p}_activation"]],
            meta[f"oswm.{p}_bias"] == "true",
            meta[f"oswm.{p}_residual"] == "true",
        )
        for p in ("encoder", "decoder")
    }
    header, ctx = read_csv(context_path)
    _, qry = read_csv(queries_path)
    ds = sum(1 for h in header if h.startswith("s"))
    da = sum(1 for h in header if h.startswith("a"))
    f = ds_max + da_max

    def x_rows(s, a):
        x = np.zeros((len(s), f))
        x[:, :ds], x[:, ds_max : ds_max + da] = s, a
        return x

    s, a = ctx[:, :ds], ctx[:, ds : ds + da]
    ns, r = ctx[:, ds + da : 2 * ds + da], ctx[:, 2 * ds + da]
    x_ctx = x_rows(s, a)
    y_ctx = np.zeros((len(ctx), f))
    y_ctx[:, :ds] = ns - s if delta else ns
    y_ctx[:, f - 1] = r
    x_q = x_rows(qry[:, :ds], qry[:, ds : ds + da])
    xm, xs = stats(x_ctx)
    ym, ys = stats(y_ctx)
    xn_ctx, xn_q, yn_ctx = normalise(x_ctx, xm, xs), normalise(x_q, xm, xs), normalise(y_ctx, ym, ys)

    enc = cfg["encoder"]
    zero_half = lambda n: np.zeros((n, e // 2))

    def enc_x(x):
        return np.concatenate(
            [branch(t, "encoder_x.state", x[:, :ds_max], *enc), branch(t, "encoder_x.action", x[:, ds_max:], *enc), zero_half(len(x))],
            axis=1,
        )

    def enc_y(y):
        return np.concatenate(
            [zero_half(len(y)), branch(t, "encoder_y.state", y[:, :ds_max], *enc), branch(t, "encoder_y.reward", y[:, f - 1 :], *enc)],
            axis=1,
        )

    n = len(ctx)
    h = np.concatenate([enc_x(xn_ctx) + enc_y(yn_ctx), enc_x(xn_q)], axis=0)
    hd = e // heads
    for l in range(layers):
        p = f"transformer.layers.{l}"
        qkv = h @ t[f"{p}.self_attn.in_proj_weight"].T + t[f"{p}.self_attn.in_proj_bias"]
        q, k, v = qkv[:, :e], qkv[:, e : 2 * e], qkv[:, 2 * e :]
        out = np.zeros_like(h)
        for hh in range(heads):
            cols = slice(hh * hd, (hh + 1) * hd)
            # Every token attends to the context tokens only.
            scores = q[:, cols] @ k[:n, cols].T / math.sqrt(hd)
            scores -= scores.max(axis=1, keepdims=True)
            w = np.exp(scores)
            w /= w.sum(axis=1, keepdims=True)
            out[:, cols] = w @ v[:n, cols]
        attn = out @ t[f"{p}.self_attn.out_proj.weight"].T + t[f"{p}.self_attn.out_proj.bias"]
        h = layer_norm(h + attn, t[f"{p}.norm1.weight"], t[f"{p}.norm1.bias"], eps)
        ffn = gelu(h @ t[f"{p}.linear1.weight"].T + t[f"{p}.linear1.bias"]) @ t[f"{p}.linear2.weight"].T + t[f"{p}.linear2.bias"]
        h = layer_norm(h + ffn, t[f"{p}.norm2.weight"], t[f"{p}.norm2.bias"], eps)
    hq = h[n:]
    dec = cfg["decoder"]
    state = branch(t, "decoder.state", hq, *dec)[:, :ds] * ys[:ds] + ym[:ds]
    reward = branch(t, "decoder.reward", hq, *dec)[:, 0] * ys[f - 1] + ym[f - 1]
    if delta:
        state = state + qry[:, :ds]
    return ds, state, reward


def main(model, context, queries, out):
    ds, state, reward = forward(model, context, queries)
    with open(out, "w") as fh:
        fh.write(",".join([f"ns{j}" for j in range(ds)] + ["r"]) + "\n")
        for srow, rv in zip(state, reward):
            fh.write(",".join(f"{v:.9g}" for v in list(srow) + [rv]) + "\n")


if __name__ == "__main__":
    if len(sys.argv) != 5:
        sys.exit(__doc__)
    main(*sys.argv[1:])
