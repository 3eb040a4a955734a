"""The OSWM model in PyTorch and a trainer for GPUs, exporting oswm's weight format.

For those who want a bigger model than a CPU trains. The model is docs/design.md §3 (the engine's
architecture, parameter for parameter and with its tensor names, so a state dict *is* a
weight file); the training is docs/design.md §4 on exactly what ``oswm train`` draws for the same
configuration (:class:`oswm._native.TrainPlan`: the prior batch of every step, its eval
position, the learning rate, the validation batch and, by default, the initial weights),
so the two trainers differ only in their arithmetic. One GPU::

    python -m oswm.torch_train --config configs/default.toml --out runs/torch-default

several GPUs (DistributedDataParallel; each rank trains on its slice of the batch)::

    torchrun --nproc_per_node 8 -m oswm.torch_train --config configs/paper.toml --out runs/paper

The run directory gets ``config.toml``, ``checkpoint.pt`` (model, AdamW state, history;
``--resume`` continues it), ``loss.csv`` (the Rust trainer's columns) and
``model.safetensors``, which ``oswm``, the engine and :class:`oswm.Model` load.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import time
from typing import List, Optional, Tuple

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from . import Model, _native, weights

__all__ = ["OSWM", "load", "export", "predict_with_context", "train", "train_step"]

_ACTIVATIONS = {"gelu": nn.GELU, "sigmoid": nn.Sigmoid, "tanh": nn.Tanh, "relu": nn.ReLU}

#: The engine's zero-std rule (oswm-infer `normalisation.rs`): a feature whose std is
#: below this times max(|mean|, 1) normalises to 0.
ZERO_STD_EPS = 4 * float(np.finfo(np.float32).eps)


class Branch(nn.Module):
    """An encoder or decoder branch ("cat" type): ``r = input(v)``, ``h = act(r)``, then
    ``depth`` times ``h = act(hidden_i(h)) (+ r)``, then ``output(h)``."""

    def __init__(self, inputs: int, outputs: int, spec: dict):
        super().__init__()
        w, bias = spec["width"], spec["bias"]
        self.input = nn.Linear(inputs, w, bias=bias)
        self.hidden = nn.ModuleList(nn.Linear(w, w, bias=bias) for _ in range(spec["depth"]))
        self.output = nn.Linear(w, outputs, bias=bias)
        self.act = _ACTIVATIONS[spec["activation"]]()
        self.residual = spec["residual"]

    def forward(self, v: torch.Tensor) -> torch.Tensor:
        r = self.input(v)
        h = self.act(r)
        for lin in self.hidden:
            t = self.act(lin(h))
            h = t + r if self.residual else t
        return self.output(h)


class Layer(nn.Module):
    """A post-norm transformer layer with PyTorch's parameter names, in which every token
    attends to the context tokens only (docs/design.md §3's mask, computed as attention over the
    context's keys: cost grows with tokens x context, not tokens squared)."""

    def __init__(self, c: dict):
        super().__init__()
        e = c["emsize"]
        self.self_attn = nn.MultiheadAttention(e, c["nhead"], dropout=0.0, batch_first=True)
        self.linear1 = nn.Linear(e, c["nhid"])
        self.linear2 = nn.Linear(c["nhid"], e)
        self.norm1 = nn.LayerNorm(e, eps=c["layer_norm_eps"])
        self.norm2 = nn.LayerNorm(e, eps=c["layer_norm_eps"])

    def forward(self, h: torch.Tensor, pos: int) -> torch.Tensor:
        ctx = h[:, :pos]
        a, _ = self.self_attn(h, ctx, ctx, need_weights=False)
        h = self.norm1(h + a)
        return self.norm2(h + self.linear2(F.gelu(self.linear1(h))))


class OSWM(nn.Module):
    """docs/design.md §3's model for a configuration dict shaped like :attr:`oswm.Model.config`.

    ``forward(x, y, pos)``: ``x``, ``y`` ``[B, T, F]`` normalised; positions ``< pos`` are
    the context (``x`` and ``y``), the rest queries (``x`` only). Returns the predicted
    normalised ``y`` of the queries, ``[B, T - pos, F]``.
    """

    def __init__(self, config: dict):
        super().__init__()
        self.config = dict(config)
        c, ds, da = config, config["max_state_dims"], config["max_action_dims"]
        q = c["emsize"] // 4
        self.encoder_x = nn.ModuleDict({"state": Branch(ds, q, c["encoder"]), "action": Branch(da, q, c["encoder"])})
        self.encoder_y = nn.ModuleDict({"state": Branch(ds, q, c["encoder"]), "reward": Branch(1, q, c["encoder"])})
        self.transformer = nn.Module()
        self.transformer.layers = nn.ModuleList(Layer(c) for _ in range(c["nlayers"]))
        self.decoder = nn.ModuleDict(
            {"state": Branch(c["emsize"], ds, c["decoder"]), "reward": Branch(c["emsize"], 1, c["decoder"])}
        )

    def forward(self, x: torch.Tensor, y: torch.Tensor, pos: int) -> torch.Tensor:
        ds = self.config["max_state_dims"]
        b, t, f = x.shape
        half = x.new_zeros(b, t, self.config["emsize"] // 2)
        ex = torch.cat([self.encoder_x["state"](x[..., :ds]), self.encoder_x["action"](x[..., ds:]), half], -1)
        cy = y[:, :pos]
        ey = torch.cat([half[:, :pos], self.encoder_y["state"](cy[..., :ds]), self.encoder_y["reward"](cy[..., -1:])], -1)
        h = torch.cat([ex[:, :pos] + ey, ex[:, pos:]], 1)
        for layer in self.transformer.layers:
            h = layer(h, pos)
        hq = h[:, pos:]
        gap = hq.new_zeros(b, t - pos, f - ds - 1)
        return torch.cat([self.decoder["state"](hq), gap, self.decoder["reward"](hq)], -1)


def init_reference_(model: OSWM) -> None:
    """The reference's initialisation (docs/design.md §3): PyTorch's defaults (which the modules
    already hold), then the attention out-projection and ``linear2`` set to zero."""
    with torch.no_grad():
        for layer in model.transformer.layers:
            for t in (layer.self_attn.out_proj.weight, layer.self_attn.out_proj.bias, layer.linear2.weight, layer.linear2.bias):
                t.zero_()


def load(path: str, device: str = "cpu") -> OSWM:
    """A weight file (f32 or f16) as a PyTorch model."""
    config = Model.load(path).config
    tensors, _ = weights.read(path)
    model = OSWM(config)
    model.load_state_dict({k: torch.from_numpy(v.copy()) for k, v in tensors.items()}, strict=True)
    return model.to(device)


def export(model: OSWM, path: str) -> None:
    """Writes ``model`` as an oswm weight file (atomically), metadata from the engine."""
    layout = weights.tensor_layout(model.config)
    state = model.state_dict()
    tensors = {name: state[name].detach().float().cpu().numpy() for name, _ in layout}
    weights.save(path, tensors, weights.metadata(model.config))


def _stats(rows: np.ndarray) -> Tuple[np.ndarray, np.ndarray]:
    """The engine's per-feature mean and unbiased std (f64 sums), zero-std rule applied."""
    r = rows.astype(np.float64)
    mean = r.mean(0)
    std = r.std(0, ddof=1) if len(r) > 1 else np.zeros_like(mean)
    # Constant when the spread is what f32 rounding of the values alone makes (the
    # engine's unit-free rule).
    peak = np.abs(r).max(0) if len(r) else np.zeros_like(mean)
    std = np.where((std <= ZERO_STD_EPS * peak) | (std.astype(np.float32) == 0), 0.0, std)
    return mean.astype(np.float32), std.astype(np.float32)


def _normalise(v: np.ndarray, mean: np.ndarray, std: np.ndarray) -> np.ndarray:
    return np.where(std > 0, (v - mean) / np.where(std > 0, std, 1), 0).astype(np.float32)


def predict_with_context(model: OSWM, context, states, actions) -> Tuple[np.ndarray, np.ndarray]:
    """The engine's inference in PyTorch, for checks: ``context`` = (states, actions,
    next_states, rewards) arrays, laid out, normalised with the context's statistics,
    one forward with the queries after the context, mapped back. Returns next states and
    rewards of the queries."""
    c = model.config
    if c.get("baseline", "none") != "none":
        # This check path has no closed-form baseline of its own: the engine's
        # (oswm.Context) fits it.
        raise ValueError(
            f"predict_with_context: a model with baseline {c['baseline']!r}; use oswm.Context"
        )
    ds_max, f = c["max_state_dims"], c["max_state_dims"] + c["max_action_dims"]
    cs, ca, cns, cr = (np.asarray(v, dtype=np.float32) for v in context)
    ca, qa = ca.reshape(len(cs), -1), np.asarray(actions, dtype=np.float32).reshape(len(states), -1)
    qs = np.asarray(states, dtype=np.float32)
    n, ds = cs.shape

    def layout_x(s, a):
        x = np.zeros((len(s), f), dtype=np.float32)
        x[:, :ds], x[:, ds_max : ds_max + a.shape[1]] = s, a
        return x

    y = np.zeros((n, f), dtype=np.float32)
    y[:, :ds] = cns - cs if c["target"] == "delta" else cns
    y[:, -1] = cr
    cx = layout_x(cs, ca)
    xm, xs = _stats(cx)
    ym, ysd = _stats(y)
    x_all = _normalise(np.concatenate([cx, layout_x(qs, qa)]), xm, xs)
    y_all = np.concatenate([_normalise(y, ym, ysd), np.zeros((len(qs), f), dtype=np.float32)])
    dev = next(model.parameters()).device
    with torch.no_grad():
        out = model(torch.from_numpy(x_all)[None].to(dev), torch.from_numpy(y_all)[None].to(dev), n)[0]
    out = out.float().cpu().numpy() * ysd + ym
    ns = out[:, :ds] + qs if c["target"] == "delta" else out[:, :ds]
    return ns, out[:, -1]


class _Plan:
    """A training configuration and what the Rust trainer draws for it."""

    def __init__(self, toml_text: str):
        self.native = _native.TrainPlan(toml_text)
        self.config = json.loads(self.native.config_json())
        self.toml = toml_text

    def batch(self, step: int, device) -> Tuple[torch.Tensor, torch.Tensor]:
        x, y, shape = self.native.training_batch(step)
        return (torch.frombuffer(x, dtype=torch.float32).reshape(shape).to(device),
                torch.frombuffer(y, dtype=torch.float32).reshape(shape).to(device))

    def validation(self, device) -> Tuple[torch.Tensor, torch.Tensor]:
        x, y, shape = self.native.validation_batch()
        return (torch.frombuffer(x, dtype=torch.float32).reshape(shape).to(device),
                torch.frombuffer(y, dtype=torch.float32).reshape(shape).to(device))


def _write_atomic(path: str, write) -> None:
    fd, tmp = tempfile.mkstemp(prefix=os.path.basename(path) + ".tmp", dir=os.path.dirname(path) or ".")
    os.close(fd)
    try:
        write(tmp)
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


def _write_text(path: str, text: str) -> None:
    def write(tmp: str) -> None:
        with open(tmp, "w", encoding="utf-8") as f:
            f.write(text)

    _write_atomic(path, write)


def _history_csv(history: List[dict]) -> str:
    lines = ["step,train_loss,val_loss,lr,grad_norm"]
    for h in history:
        val = "" if h["val_loss"] is None else f"{h['val_loss']:.6e}"
        lines.append(f"{h['step']},{h['train_loss']:.6e},{val},{h['lr']:.6e},{h['grad_norm']:.4e}")
    return "\n".join(lines) + "\n"


def train_step(net, model, opt, batch, clip_norm: float, bf16: bool = False):
    """One update on ``batch = (x, y, pos)``: the PFN loss at the queries, its backward
    pass, gradient clipping and the optimiser step (``net`` is ``model``, or its
    DistributedDataParallel wrapper). Returns the loss tensor and the gradient norm; a
    non-finite loss skips nothing, so the caller checks it."""
    x, y, pos = batch
    with torch.autocast(x.device.type, dtype=torch.bfloat16, enabled=bf16):
        loss = F.mse_loss(net(x, y, pos).float(), y[:, pos:])
    opt.zero_grad(set_to_none=True)
    loss.backward()
    norm = float(torch.nn.utils.clip_grad_norm_(model.parameters(), clip_norm))
    opt.step()
    return loss, norm


def train(
    config_path: str,
    out: str,
    device: str = "cuda",
    resume: bool = False,
    max_steps: Optional[int] = None,
    bf16: bool = False,
    rust_init: bool = True,
    log=print,
) -> List[dict]:
    """Trains (or with ``resume`` continues) the run in ``out``; returns its history.

    ``max_steps`` stops after that many updates in this call (the run stays resumable);
    ``bf16`` runs the forward and backward under bf16 autocast (f32 master weights);
    ``rust_init=False`` draws PyTorch's own initialisation instead of ``oswm train``'s.
    Under ``torchrun`` the ranks split each batch (its size must divide by their number).
    """
    with open(config_path, "r", encoding="utf-8") as f:
        plan = _Plan(f.read())
    c = plan.config
    world = int(os.environ.get("WORLD_SIZE", "1"))
    rank = int(os.environ.get("RANK", "0"))
    if world > 1:
        import torch.distributed as dist

        if c["batch_size"] % world:
            raise ValueError(f"batch_size {c['batch_size']} does not divide by {world} ranks")
        dist.init_process_group("nccl" if device.startswith("cuda") else "gloo")
        if device.startswith("cuda"):
            device = f"cuda:{int(os.environ.get('LOCAL_RANK', '0'))}"
            torch.cuda.set_device(device)
    initial_bytes = plan.native.initial_model()
    torch.manual_seed(c["seed"])
    model = OSWM(Model.from_bytes(initial_bytes).config)
    if rust_init:
        tensors, _ = weights.parse(initial_bytes)
        model.load_state_dict({k: torch.from_numpy(v) for k, v in tensors.items()})
    else:
        init_reference_(model)
    model.to(device)
    opt = torch.optim.AdamW(
        model.parameters(), lr=c["lr"], betas=(c["beta1"], c["beta2"]), eps=c["eps"], weight_decay=c["weight_decay"]
    )
    history: List[dict] = []
    step = 0
    os.makedirs(out, exist_ok=True)
    ckpt = os.path.join(out, "checkpoint.pt")
    if resume:
        state = torch.load(ckpt, map_location=device, weights_only=False)
        if state["config_json"] != plan.native.config_json():
            raise ValueError(f"{ckpt}: written with another configuration than {config_path}")
        model.load_state_dict(state["model"])
        opt.load_state_dict(state["optimizer"])
        history, step = state["history"], state["step"]
    elif os.path.exists(ckpt):
        raise FileExistsError(f"{out} holds a run already: pass --resume to continue it")
    net = model
    if world > 1:
        net = torch.nn.parallel.DistributedDataParallel(model)
    vx, vy = plan.validation(device)
    vpos = plan.native.validation_eval_pos()
    steps = c["steps"] if max_steps is None else min(c["steps"], step + max_steps)
    t0, start = time.perf_counter(), step

    def save() -> None:
        if rank != 0:
            return
        state = {"model": model.state_dict(), "optimizer": opt.state_dict(), "history": history,
                 "step": step, "config_json": plan.native.config_json()}
        _write_atomic(ckpt, lambda p: torch.save(state, p))
        export(model, os.path.join(out, "model.safetensors"))
        _write_text(os.path.join(out, "loss.csv"), _history_csv(history))
        _write_text(os.path.join(out, "config.toml"), plan.toml)

    def validation_loss() -> float:
        with torch.no_grad(), torch.autocast(device.split(":")[0], dtype=torch.bfloat16, enabled=bf16):
            return float(F.mse_loss(model(vx, vy, vpos).float(), vy[:, vpos:]))

    while step < steps:
        x, y = plan.batch(step, device)
        if world > 1:
            x, y = x[rank::world], y[rank::world]
        pos = plan.native.eval_pos(step)
        lr = plan.native.learning_rate(step)
        for g in opt.param_groups:
            g["lr"] = lr
        loss, norm = train_step(net, model, opt, (x, y, pos), c["clip_norm"], bf16)
        if not torch.isfinite(loss):
            raise FloatingPointError(f"step {step}: the loss is {float(loss)}")
        logged = loss.detach().clone()
        if world > 1:  # the whole batch's loss: the mean of the ranks' equal slices
            torch.distributed.all_reduce(logged)
            logged = logged / world
        step += 1
        val = validation_loss() if rank == 0 and (step % c["eval_every"] == 0 or step == c["steps"]) else None
        history.append({"step": step, "train_loss": float(logged), "val_loss": val, "lr": lr, "grad_norm": norm})
        if val is not None:
            rate = (step - start) / (time.perf_counter() - t0)
            log(f"step {step}/{c['steps']} loss {float(logged):.4f} val {val:.4f} lr {lr:.2e} {rate:.2f} steps/s")
        if step % c["checkpoint_every"] == 0:
            save()
    save()
    if world > 1:
        torch.distributed.destroy_process_group()
    return history


def main(argv: Optional[List[str]] = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m oswm.torch_train", description=__doc__.splitlines()[0])
    ap.add_argument("--config", required=True, help="training configuration (the TOML `oswm train` reads)")
    ap.add_argument("--out", required=True, help="run directory")
    ap.add_argument("--device", default="cuda" if torch.cuda.is_available() else "cpu")
    ap.add_argument("--resume", action="store_true", help="continue the run in --out")
    ap.add_argument("--max-steps", type=int, help="stop after this many updates in this call")
    ap.add_argument("--bf16", action="store_true", help="bf16 autocast for forward and backward")
    ap.add_argument("--torch-init", action="store_true", help="PyTorch's own init instead of oswm train's")
    a = ap.parse_args(argv)
    try:
        train(a.config, a.out, a.device, a.resume, a.max_steps, a.bf16, not a.torch_init)
    except (OSError, ValueError, FloatingPointError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
