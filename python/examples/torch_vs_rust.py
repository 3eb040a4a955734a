"""The PyTorch trainer beside `oswm train` on one configuration: both from the same
initial weights on the same batches; their loss curves as a table and a plot.

Needs torch and matplotlib. From the repository root, with the CLI built:

    python python/examples/torch_vs_rust.py --config configs/torch-check.toml \
        --out results/python/torch-vs-rust
"""

import argparse
import csv
import os
import platform
import subprocess
import time

import torch

from oswm import torch_train


def history(path):
    with open(path) as f:
        return [
            (int(r["step"]), float(r["train_loss"]), float(r["val_loss"]) if r["val_loss"] else None)
            for r in csv.DictReader(f)
        ]


def cpu_name() -> str:
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.startswith("model name"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "unknown CPU"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--config", default="configs/torch-check.toml")
    ap.add_argument("--out", default="results/python/torch-vs-rust")
    ap.add_argument("--runs", default="runs/torch-vs-rust", help="where the two run directories go")
    ap.add_argument("--cli", default="target/release/oswm")
    ap.add_argument("--threads", type=int, default=1, help="threads of each trainer")
    args = ap.parse_args()
    os.makedirs(args.out, exist_ok=True)
    rust_dir, torch_dir = os.path.join(args.runs, "rust"), os.path.join(args.runs, "torch")
    env = dict(os.environ, RAYON_NUM_THREADS=str(args.threads))
    t0 = time.perf_counter()
    subprocess.run([args.cli, "train", "--config", args.config, "--out", rust_dir], check=True, env=env)
    rust_s = time.perf_counter() - t0
    torch.set_num_threads(args.threads)
    t0 = time.perf_counter()
    torch_train.train(args.config, torch_dir, device="cpu")
    torch_s = time.perf_counter() - t0
    a, b = history(os.path.join(rust_dir, "loss.csv")), history(os.path.join(torch_dir, "loss.csv"))

    lines = [
        f"# PyTorch trainer beside `oswm train`: `{args.config}`",
        "",
        f"`python python/examples/torch_vs_rust.py --config {args.config} --out {args.out}`; "
        f"{cpu_name()}, {args.threads} thread(s) each, torch {torch.__version__}. Same initial weights, "
        f"batches, eval positions and learning rates; wall time {rust_s:.0f} s (Rust) and {torch_s:.0f} s "
        "(PyTorch, f32), the machine shared with other jobs.",
        "",
        "| step | train loss, Rust | train loss, PyTorch | validation loss, Rust | validation loss, PyTorch |",
        "|---:|---:|---:|---:|---:|",
    ]
    for (s, ta, va), (_, tb, vb) in zip(a, b):
        if va is not None:
            lines.append(f"| {s} | {ta:.5f} | {tb:.5f} | {va:.5f} | {vb:.5f} |")
    with open(os.path.join(args.out, "torch_vs_rust.md"), "w") as f:
        f.write("\n".join(lines) + "\n")

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 4.2))
    ax.plot([s for s, _, _ in a], [t for _, t, _ in a], color="tab:blue", alpha=0.35, lw=1, label="train, oswm train (Rust)")
    ax.plot([s for s, _, _ in b], [t for _, t, _ in b], color="tab:orange", alpha=0.35, lw=1, ls="--", label="train, torch_train (PyTorch)")
    ax.plot([s for s, _, v in a if v is not None], [v for _, _, v in a if v is not None], "o-", color="tab:blue", label="validation, Rust")
    ax.plot([s for s, _, v in b if v is not None], [v for _, _, v in b if v is not None], "x--", color="tab:orange", label="validation, PyTorch")
    ax.set_xlabel("training step")
    ax.set_ylabel("MSE on normalised y (query positions)")
    ax.set_yscale("log")
    ax.set_title(f"Same run, two trainers: {os.path.basename(args.config)}")
    ax.legend()
    fig.tight_layout()
    fig.savefig(os.path.join(args.out, "torch_vs_rust.png"), dpi=120)
    print("\n".join(lines))


if __name__ == "__main__":
    main()
