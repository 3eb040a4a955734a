"""Seconds per PyTorch training step of one configuration, timed as `cargo bench -p
oswm-train --bench train_step` times oswm's: a prior batch (drawn by the Rust side, as
`oswm train` draws it), forward and backward at eval position 800, gradient clipping and
AdamW, after one warm-up step; the median and the minimum.

Needs torch. From the repository root:

    python python/examples/torch_step_time.py --config configs/default.toml [--bf16]

To time what PyTorch runs on an AVX2-only CPU on one with AVX-512, cap its three kernel
libraries (`tools/experiments/bench/avx2_emulation.sh` does): ATEN_CPU_CAPABILITY=avx2 (ATen's
own kernels), MKL_ENABLE_INSTRUCTIONS=AVX2 (its f32 products) and
ONEDNN_MAX_CPU_ISA=AVX2 (oneDNN, which bf16 autocast uses).
"""

import argparse
import os
import statistics
import time

import torch

from oswm import Model, weights
from oswm.torch_train import OSWM, _Plan, train_step


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--config", default="configs/default.toml")
    ap.add_argument("--reps", type=int, default=9, help="timed steps after the warm-up")
    ap.add_argument("--bf16", action="store_true", help="bf16 autocast for forward and backward")
    ap.add_argument("--pos", type=int, default=800, help="eval position (context length)")
    args = ap.parse_args()
    with open(args.config, "r", encoding="utf-8") as f:
        plan = _Plan(f.read())
    c = plan.config
    initial = plan.native.initial_model()
    model = OSWM(Model.from_bytes(initial).config)
    tensors, _ = weights.parse(initial)
    model.load_state_dict({k: torch.from_numpy(v) for k, v in tensors.items()})
    opt = torch.optim.AdamW(
        model.parameters(), lr=c["lr"], betas=(c["beta1"], c["beta2"]), eps=c["eps"], weight_decay=c["weight_decay"]
    )
    times = []
    for step in range(args.reps + 1):
        t = time.perf_counter()
        x, y = plan.batch(step, "cpu")
        pos = min(args.pos, x.shape[1] - 2)
        train_step(model, model, opt, (x, y, pos), c["clip_norm"], args.bf16)
        if step > 0:
            times.append(time.perf_counter() - t)
    caps = ", ".join(f"{k}={os.environ[k]}" for k in ("ATEN_CPU_CAPABILITY", "MKL_ENABLE_INSTRUCTIONS",
                                                       "ONEDNN_MAX_CPU_ISA") if k in os.environ)
    n_params = sum(p.numel() for p in model.parameters())
    print(
        f"torch {torch.__version__} step {os.path.basename(args.config)} {'bf16 autocast' if args.bf16 else 'f32'}, "
        f"{n_params} params, batch {x.shape[0]} x {x.shape[1]}, {torch.get_num_threads()} threads, "
        f"ATen {torch.backends.cpu.get_cpu_capability()}{' (' + caps + ')' if caps else ''}: "
        f"median {statistics.median(times):.2f} s, min {min(times):.2f} s"
    )


if __name__ == "__main__":
    main()
