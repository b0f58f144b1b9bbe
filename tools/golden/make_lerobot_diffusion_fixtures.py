"""Writes the LeRobot DiffusionPolicy fixtures of crates/import/tests/lerobot_parity.rs by running
LeRobot's own code (lerobot 0.4.4: modeling_diffusion.py, its processors and diffusers'
schedulers).

Two tiny policies, each saved with LeRobot's `save_pretrained` (config.json and the pre- and
post-processor with their statistics files) into crates/import/tests/fixtures/lerobot-<name>/:
- `default`: LeRobot's defaults (one camera encoder shared by both cameras, GroupNorm, FiLM with
  scale, DDPM over the 100 training steps, MEAN_STD pixels with ImageNet statistics, MIN_MAX
  state and action, action dimension 2 constant in the data);
- `variant`: one encoder per camera, frozen BatchNorm, FiLM without scale, DDIM with 10 steps,
  MIN_MAX pixels, MEAN_STD state.
Every weight (and BatchNorm buffer) is `hash_weights.value(name, shape)` of its LeRobot name, so
`model.safetensors` (65 MB) is not committed: the Rust test writes it back from the names and
shapes in `expected.safetensors`'s metadata. `expected.safetensors` holds the inputs (images as
uint8, raw state), the noise (x_T and, for DDPM, each step's noise as LeRobot drew it, recorded
by wrapping diffusers' `randn_tensor`), and LeRobot's global condition, its UNet output at the
first timestep and its unnormalised action chunk.

Run from the repository root (tools/check_lerobot.sh makes the same venv):
    python3 -m venv .venv-lerobot && .venv-lerobot/bin/pip install lerobot==0.4.4
    .venv-lerobot/bin/python tools/golden/make_lerobot_diffusion_fixtures.py
"""

import json
import pathlib
import shutil
import sys

import numpy as np
import torch
from safetensors.torch import save_file

sys.path.insert(0, str(pathlib.Path(__file__).parent))
import hash_weights  # noqa: E402

import diffusers.schedulers.scheduling_ddpm as scheduling_ddpm  # noqa: E402
from lerobot.configs.types import FeatureType, NormalizationMode, PolicyFeature  # noqa: E402
from lerobot.policies.diffusion.configuration_diffusion import DiffusionConfig  # noqa: E402
from lerobot.policies.diffusion.modeling_diffusion import DiffusionPolicy  # noqa: E402
from lerobot.policies.factory import make_pre_post_processors  # noqa: E402

OUT = pathlib.Path("crates/import/tests/fixtures")
CAMERAS = ["observation.images.top", "observation.images.wrist"]
SIZE, CROP = 84, 76
STATE, ACTION, BATCH = 3, 3, 2
IMAGENET = ([0.485, 0.456, 0.406], [0.229, 0.224, 0.225])


def config(name: str) -> DiffusionConfig:
    features = {k: PolicyFeature(type=FeatureType.VISUAL, shape=(3, SIZE, SIZE)) for k in CAMERAS}
    features["observation.state"] = PolicyFeature(type=FeatureType.STATE, shape=(STATE,))
    common = dict(
        input_features=features,
        output_features={"action": PolicyFeature(type=FeatureType.ACTION, shape=(ACTION,))},
        crop_shape=(CROP, CROP),
        down_dims=(64, 128, 256),
        device="cpu",
    )
    if name == "default":
        return DiffusionConfig(**common)
    return DiffusionConfig(
        **common,
        use_separate_rgb_encoder_per_camera=True,
        use_group_norm=False,
        use_film_scale_modulation=False,
        noise_scheduler_type="DDIM",
        num_inference_steps=10,
        normalization_mapping={
            "VISUAL": NormalizationMode.MIN_MAX,
            "STATE": NormalizationMode.MEAN_STD,
            "ACTION": NormalizationMode.MIN_MAX,
        },
    )


def stats(rng: np.random.Generator) -> dict:
    t = lambda a: torch.tensor(np.asarray(a, dtype=np.float32))  # noqa: E731
    state_min = rng.uniform(-1.0, 0.0, STATE)
    action_min = rng.uniform(-0.5, 0.5, ACTION)
    action_max = action_min + rng.uniform(0.5, 2.0, ACTION)
    action_max[2] = action_min[2]  # a constant action dimension: LeRobot divides by eps there
    out = {
        "observation.state": {
            "min": t(state_min),
            "max": t(state_min + rng.uniform(0.5, 2.0, STATE)),
            "mean": t(rng.uniform(-0.2, 0.2, STATE)),
            "std": t(rng.uniform(0.3, 1.0, STATE)),
        },
        "action": {"min": t(action_min), "max": t(action_max)},
    }
    for i, key in enumerate(CAMERAS):
        lo = rng.uniform(0.0, 0.2, 3)
        out[key] = {
            # ImageNet's, as lerobot-train writes them by default; a second camera's differ.
            "mean": t(np.reshape(IMAGENET[0], (3, 1, 1)) + 0.05 * i),
            "std": t(np.reshape(IMAGENET[1], (3, 1, 1)) + 0.02 * i),
            "min": t(np.reshape(lo, (3, 1, 1))),
            "max": t(np.reshape(lo + rng.uniform(0.6, 0.8, 3), (3, 1, 1))),
        }
    return out


def main() -> None:
    torch.manual_seed(0)
    for index, name in enumerate(["default", "variant"]):
        rng = np.random.default_rng(20 + index)
        cfg = config(name)
        policy = DiffusionPolicy(cfg).eval()
        weights = {}
        with torch.no_grad():
            for key, tensor in policy.state_dict().items():
                if key.endswith("num_batches_tracked"):
                    continue
                if not key.endswith("pos_grid"):
                    tensor.copy_(torch.from_numpy(hash_weights.value(key, tuple(tensor.shape))))
                weights[key] = list(tensor.shape)
        preprocessor, postprocessor = make_pre_post_processors(cfg, dataset_stats=stats(rng))
        out = OUT / f"lerobot-{name}"
        shutil.rmtree(out, ignore_errors=True)
        policy.save_pretrained(out)
        preprocessor.save_pretrained(out)
        postprocessor.save_pretrained(out)
        (out / "model.safetensors").unlink()  # regenerated by the test from the names

        to = cfg.n_obs_steps
        images = rng.integers(0, 256, (len(CAMERAS), BATCH, to, 3, SIZE, SIZE), dtype=np.uint8)
        state = rng.uniform(-1.0, 1.0, (BATCH, to, STATE)).astype(np.float32)
        batch = {key: torch.from_numpy(images[i]).float() / 255 for i, key in enumerate(CAMERAS)}
        batch["observation.state"] = torch.from_numpy(state)
        batch = preprocessor(batch)
        batch["observation.images"] = torch.stack([batch[k] for k in cfg.image_features], dim=-4)
        x_t = torch.from_numpy(rng.standard_normal((BATCH, cfg.horizon, ACTION)).astype(np.float32))

        recorded = []
        draw = scheduling_ddpm.randn_tensor

        def recording(*args, **kwargs):
            noise = draw(*args, **kwargs)
            recorded.append(noise.clone())
            return noise

        scheduling_ddpm.randn_tensor = recording
        with torch.no_grad():
            diffusion = policy.diffusion
            cond = diffusion._prepare_global_conditioning(batch)
            diffusion.noise_scheduler.set_timesteps(diffusion.num_inference_steps)
            first_t = int(diffusion.noise_scheduler.timesteps[0])
            first_output = diffusion.unet(x_t, torch.full((BATCH,), first_t, dtype=torch.long), global_cond=cond)
            chunk = diffusion.conditional_sample(BATCH, global_cond=cond, noise=x_t.clone())
            actions = postprocessor(chunk)
        scheduling_ddpm.randn_tensor = draw
        steps = len(diffusion.noise_scheduler.timesteps)
        if recorded:  # DDPM adds noise at every step but the last (t = 0)
            assert len(recorded) == steps - 1, (len(recorded), steps)
            recorded.append(torch.zeros_like(recorded[0]))

        tensors = {
            "images": torch.from_numpy(np.ascontiguousarray(images)),
            "state": torch.from_numpy(state),
            "noise_initial": x_t,
            "global_cond": cond.contiguous(),
            "first_unet_output": first_output.contiguous(),
            "actions": actions.contiguous(),
        }
        if recorded:
            tensors["noise_steps"] = torch.stack(recorded).contiguous()
        meta = {
            "weights": json.dumps(weights),
            "first_timestep": str(first_t),
            "cameras": json.dumps(CAMERAS),
        }
        save_file(tensors, str(out / "expected.safetensors"), metadata=meta)
        print(f"{out}: {len(weights)} weight tensors, {steps} sampling steps, chunk {tuple(actions.shape)}")


if __name__ == "__main__":
    main()
