"""Exports a Diffusion Policy checkpoint (real-stanford/diffusion_policy's `.ckpt`, a dill pickle
of {cfg, state_dicts, pickles}) as the two files `stereopolicy import` reads:
- `model.safetensors`: the averaged weights (`state_dicts['ema_model']`, what DP's eval.py runs
  when training used EMA; `state_dicts['model']` otherwise), every tensor cloned because DP's
  encoder registers each backbone twice (safetensors refuses shared storage);
- `config.json`: the run's config, resolved, in its key order (the condition follows the order of
  `shape_meta.obs`).

It needs only torch, dill, omegaconf and safetensors (not diffusion_policy, hydra or robomimic):
    pip install torch dill omegaconf safetensors
    python tools/export_diffusion_policy.py data/outputs/.../checkpoints/latest.ckpt dp-export/
    stereopolicy import --from dp-export --out my-policy
"""

import json
import pathlib
import sys

import dill
import torch
from omegaconf import OmegaConf
from safetensors.torch import save_file


def export(ckpt: str, out: str) -> None:
    payload = torch.load(ckpt, map_location="cpu", pickle_module=dill, weights_only=False)
    states = payload["state_dicts"]
    which = "ema_model" if "ema_model" in states else "model"
    tensors = {k: v.detach().clone().contiguous() for k, v in states[which].items()}
    # DP's configs use an `eval` resolver (n_action_steps); train.py resolves before saving, but
    # a config saved unresolved still resolves here.
    if not OmegaConf.has_resolver("eval"):
        OmegaConf.register_new_resolver("eval", eval)
    cfg = OmegaConf.to_container(payload["cfg"], resolve=True)
    folder = pathlib.Path(out)
    folder.mkdir(parents=True, exist_ok=True)
    save_file(tensors, str(folder / "model.safetensors"), metadata={"state_dict": which})
    (folder / "config.json").write_text(json.dumps(cfg, indent=2))
    print(f"{folder}: {len(tensors)} tensors of {which}, config.json")


if __name__ == "__main__":
    if len(sys.argv) != 3:
        sys.exit("usage: export_diffusion_policy.py CHECKPOINT.ckpt OUT_DIR")
    export(sys.argv[1], sys.argv[2])
