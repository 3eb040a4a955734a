"""Saves a checkpoint of the reference implementation (automl/oswm, a `torch.save`d
state dict such as saved_models/exp_seed_1.pt) as safetensors, for
`oswm convert --from-reference`.

    python tools/reference_to_safetensors.py exp_seed_1.pt exp_seed_1.safetensors
    cargo run --release -- convert --from-reference exp_seed_1.safetensors --out oswm.safetensors --nhead 4

Needs torch and safetensors (pip install torch safetensors); nothing else in the
project does.
"""

import sys

import torch
from safetensors.torch import save_file


def main(src: str, dst: str) -> None:
    state = torch.load(src, map_location="cpu", weights_only=False)
    if not isinstance(state, dict):  # a whole module was saved
        state = state.state_dict()
    save_file({k: v.detach().contiguous().float() for k, v in state.items()}, dst)


if __name__ == "__main__":
    if len(sys.argv) != 3:
        sys.exit("usage: reference_to_safetensors.py STATE.pt OUT.safetensors")
    main(sys.argv[1], sys.argv[2])
