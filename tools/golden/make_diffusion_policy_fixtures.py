"""Writes the Diffusion Policy fixtures of crates/import/tests/diffusion_policy_parity.rs: two tiny
`DiffusionUnetHybridImagePolicy` checkpoints (real-stanford/diffusion_policy), exported with
tools/export_diffusion_policy.py, and what DP computes on one observation and noise.

DP itself is not on PyPI, so its policy is assembled here from the code it runs:
- the observation encoder is robomimic 0.2.0's own (`ObservationEncoder` with one `VisualCore`
  per camera: ResNet18Conv, SpatialSoftmax(32, temperature 1), Linear(., 64), the encoder's ReLU),
  the version DP pins, built as DP's robomimic config builds it;
- the UNet is tools/golden/reference_unet.py (DP's ConditionalUnet1D, parameter names kept);
- the schedulers are diffusers' DDPMScheduler / DDIMScheduler;
- DP's own glue is mirrored line for line from diffusion_unet_hybrid_image_policy.py: BatchNorm
  swapped for GroupNorm(C // 16) when `obs_encoder_group_norm`, the centre crop of
  `eval_fixed_crop` (torchvision's center_crop), the normalizer's `x * scale + offset` per obs
  key, the step-major global condition, the `conditional_sample` loop, the unnormalised chunk
  and its executed slice [To - 1, To - 1 + n_action_steps).

The state dict carries DP's own key names: `obs_encoder.obs_nets.<key>.{backbone,pool,nets}.*`
(each backbone registered twice, as `backbone` and `nets.0`), `model.*`, the normalizer's
`normalizer.params_dict.<key>.*`, the `_dummy_variable`s. It is saved in a `.ckpt` as DP's
workspace saves one (torch.save with dill: {cfg, state_dicts: {model, ema_model, optimizer},
pickles}) and exported by tools/export_diffusion_policy.py, so the fixture also proves the
export. The exported `model.safetensors` (90 MB) is not committed: every weight is
`hash_weights.value(name, shape)` of its DP name, so the Rust test writes the file back from
`expected.safetensors`'s metadata (`weights`: hashed names and shapes; `aliases`: names holding
another name's tensor) and `rest.safetensors` (the tensors that are not hashed: the softmax
grids and temperature, BatchNorm counters, the normalizer, the dummies).

Fixtures (crates/import/tests/fixtures/dp-<name>/):
- `lift`: robomimic lift's shape_meta (two 84x84 cameras, then eef_pos, eef_quat, gripper_qpos;
  cameras first, as ours), centre crop 76, GroupNorm, FiLM with scale, DDPM over 100 steps,
  DP's image range normalizer (scale 2, offset -1), a constant action dimension;
- `pusht`: the state first (agent_pos, then a 96x96 image), crop 84, frozen BatchNorm
  (obs_encoder_group_norm false), FiLM bias only (cond_predict_scale false), DDIM with 10 of 100
  steps, a per-channel image normalizer.

Run from the repository root, in a venv with (python 3.11):
    pip install torch==2.15.0 torchvision==0.29.2 diffusers==0.43.0 safetensors==0.8.0 \
        numpy==2.4.6 dill omegaconf && pip install --no-deps robomimic==0.2.0
    python tools/golden/make_diffusion_policy_fixtures.py
"""

import json
import pathlib
import shutil
import subprocess
import sys
import tempfile
from collections import OrderedDict

import dill
import numpy as np
import torch
import torch.nn as nn
import torchvision.transforms.functional as TVF
from omegaconf import OmegaConf
from safetensors.torch import load_file, save_file

HERE = pathlib.Path(__file__).parent
sys.path.insert(0, str(HERE))
import hash_weights  # noqa: E402
from reference_unet import ConditionalUnet1D  # noqa: E402

import diffusers.schedulers.scheduling_ddpm as scheduling_ddpm  # noqa: E402
import diffusers.schedulers.scheduling_ddim as scheduling_ddim  # noqa: E402
import robomimic.models.base_nets as rmbn  # noqa: E402,F401  (registers VisualCore)
import robomimic.models.obs_nets as rmon  # noqa: E402

OUT = pathlib.Path("crates/import/tests/fixtures")
BATCH = 2
DOWN_DIMS = [64, 128, 256]


def shape_meta(name: str) -> dict:
    if name == "lift":
        obs = OrderedDict(
            agentview_image={"shape": [3, 84, 84], "type": "rgb"},
            robot0_eye_in_hand_image={"shape": [3, 84, 84], "type": "rgb"},
            robot0_eef_pos={"shape": [3]},
            robot0_eef_quat={"shape": [4]},
            robot0_gripper_qpos={"shape": [2]},
        )
        return {"obs": obs, "action": {"shape": [7]}}
    obs = OrderedDict(
        agent_pos={"shape": [2], "type": "low_dim"},
        image={"shape": [3, 96, 96], "type": "rgb"},
    )
    return {"obs": obs, "action": {"shape": [2]}}


def config(name: str) -> dict:
    """A DP run's config as train.py saves it (resolved), the policy section in DP's key order."""
    meta = shape_meta(name)
    lift = name == "lift"
    scheduler = {
        "_target_": "diffusers.schedulers.scheduling_ddpm.DDPMScheduler",
        "num_train_timesteps": 100,
        "beta_start": 0.0001,
        "beta_end": 0.02,
        "beta_schedule": "squaredcos_cap_v2",
        "variance_type": "fixed_small",
        "clip_sample": True,
        "prediction_type": "epsilon",
    }
    if not lift:
        scheduler = {
            "_target_": "diffusers.schedulers.scheduling_ddim.DDIMScheduler",
            "num_train_timesteps": 100,
            "beta_start": 0.0001,
            "beta_end": 0.02,
            "beta_schedule": "squaredcos_cap_v2",
            "clip_sample": True,
            "set_alpha_to_one": True,
            "steps_offset": 0,
            "prediction_type": "epsilon",
        }
    policy = {
        "_target_": "diffusion_policy.policy.diffusion_unet_hybrid_image_policy.DiffusionUnetHybridImagePolicy",
        "shape_meta": meta,
        "noise_scheduler": scheduler,
        "horizon": 16,
        "n_action_steps": 8,
        "n_obs_steps": 2,
        "num_inference_steps": 100 if lift else 10,
        "obs_as_global_cond": True,
        "crop_shape": [76, 76] if lift else [84, 84],
        "diffusion_step_embed_dim": 128,
        "down_dims": DOWN_DIMS,
        "kernel_size": 5,
        "n_groups": 8,
        "cond_predict_scale": lift,
        "obs_encoder_group_norm": lift,
        "eval_fixed_crop": True,
    }
    return {
        "name": "train_diffusion_unet_hybrid",
        "_target_": "diffusion_policy.workspace.train_diffusion_unet_hybrid_workspace.TrainDiffusionUnetHybridWorkspace",
        "task_name": "lift_image" if lift else "pusht_image",
        "shape_meta": meta,
        "horizon": 16,
        "n_obs_steps": 2,
        "n_action_steps": 8,
        "obs_as_global_cond": True,
        "policy": policy,
        "training": {"use_ema": True, "seed": 42},
    }


def obs_encoder(policy: dict) -> rmon.ObservationEncoder:
    """robomimic's ObservationEncoder as DP's robomimic config (bc_rnn, image) builds it: a
    VisualCore per camera on the crop shape, low-dim keys flattened, the ReLU after each net;
    then DP's GroupNorm swap."""
    encoder = rmon.ObservationEncoder(feature_activation=nn.ReLU)
    crop = policy["crop_shape"]
    for key, attr in policy["shape_meta"]["obs"].items():
        if attr.get("type", "low_dim") != "rgb":
            encoder.register_obs_key(name=key, shape=attr["shape"])
            continue
        encoder.register_obs_key(
            name=key,
            shape=[attr["shape"][0], *crop],
            net_class="VisualCore",
            net_kwargs={
                "input_shape": [attr["shape"][0], *crop],
                "backbone_class": "ResNet18Conv",
                "backbone_kwargs": {"pretrained": False, "input_coord_conv": False},
                "pool_class": "SpatialSoftmax",
                "pool_kwargs": {
                    "num_kp": 32,
                    "learnable_temperature": False,
                    "temperature": 1.0,
                    "noise_std": 0.0,
                },
                "flatten": True,
                "feature_dimension": 64,
            },
        )
    encoder.make()
    if policy["obs_encoder_group_norm"]:
        swap_batch_norm(encoder)
    return encoder.eval()


def swap_batch_norm(module: nn.Module) -> None:
    """DP's replace_submodules(BatchNorm2d -> GroupNorm(num_features // 16, num_features))."""
    for name, child in module.named_children():
        if isinstance(child, nn.BatchNorm2d):
            setattr(module, name, nn.GroupNorm(child.num_features // 16, child.num_features))
        else:
            swap_batch_norm(child)


def normalizer(policy: dict, rng: np.random.Generator, name: str) -> dict:
    """DP's LinearNormalizer params_dict: per key scale, offset and input_stats. Low-dim keys and
    the action by DP's range fit (`limits`, [-1, 1], range_eps 1e-4); cameras by
    get_image_range_normalizer (scale 2, offset -1) or, for `pusht`, a per-channel affine."""
    out = {}

    def limits(dim: int, constant: list) -> dict:
        lo = rng.uniform(-1.0, 0.5, dim).astype(np.float32)
        hi = (lo + rng.uniform(0.2, 2.0, dim)).astype(np.float32)
        for d in constant:
            hi[d] = lo[d]
        rng_ = hi - lo
        ignore = rng_ < 1e-4
        rng_[ignore] = 2.0
        scale = (2.0 / rng_).astype(np.float32)
        offset = (-1.0 - scale * lo).astype(np.float32)
        offset[ignore] = (0.0 - lo[ignore]).astype(np.float32)
        return {
            "scale": scale,
            "offset": offset,
            "input_stats": {
                "min": lo,
                "max": hi,
                "mean": ((lo + hi) / 2).astype(np.float32),
                "std": (rng_ / 4).astype(np.float32),
            },
        }

    for key, attr in policy["shape_meta"]["obs"].items():
        if attr.get("type", "low_dim") == "rgb":
            if name == "lift":
                scale, offset = np.array([2.0], np.float32), np.array([-1.0], np.float32)
            else:
                scale = rng.uniform(1.5, 3.0, 3).astype(np.float32)
                offset = (-0.5 * scale + rng.uniform(-0.1, 0.1, 3)).astype(np.float32)
            stats = {s: np.array([v], np.float32) for s, v in
                     [("min", 0.0), ("max", 1.0), ("mean", 0.5), ("std", np.sqrt(1 / 12))]}
            out[key] = {"scale": scale, "offset": offset, "input_stats": stats}
        else:
            out[key] = limits(attr["shape"][0], [])
    action_dim = policy["shape_meta"]["action"]["shape"][0]
    out["action"] = limits(action_dim, [action_dim - 1] if name == "lift" else [])
    return out


def flat_normalizer(params: dict) -> dict:
    flat = {}
    for key, entry in params.items():
        prefix = f"normalizer.params_dict.{key}"
        flat[f"{prefix}.scale"] = torch.from_numpy(entry["scale"])
        flat[f"{prefix}.offset"] = torch.from_numpy(entry["offset"])
        for stat, v in entry["input_stats"].items():
            flat[f"{prefix}.input_stats.{stat}"] = torch.from_numpy(v)
    return flat


def hash_parameters(prefix: str, module: nn.Module) -> None:
    """Every parameter and float buffer its hash value by DP name (first registration), except the
    spatial softmax's grid and temperature, which keep their values."""
    with torch.no_grad():
        for names in (module.named_parameters(), module.named_buffers()):
            for name, tensor in names:
                full = f"{prefix}{name}"
                if name.endswith(("pos_x", "pos_y", "temperature", "num_batches_tracked")):
                    continue
                tensor.copy_(torch.from_numpy(hash_weights.value(full, tuple(tensor.shape))))


def scheduler(cfg: dict):
    kwargs = {k: v for k, v in cfg.items() if k != "_target_"}
    if cfg["_target_"].endswith("DDIMScheduler"):
        return scheduling_ddim.DDIMScheduler(**kwargs)
    return scheduling_ddpm.DDPMScheduler(**kwargs)


def main() -> None:
    torch.manual_seed(0)
    for index, name in enumerate(["lift", "pusht"]):
        rng = np.random.default_rng(40 + index)
        cfg = config(name)
        policy = cfg["policy"]
        meta = policy["shape_meta"]
        encoder = obs_encoder(policy)
        action_dim = meta["action"]["shape"][0]
        feature_dim = encoder.output_shape()[0]
        unet = ConditionalUnet1D(
            input_dim=action_dim,
            global_cond_dim=feature_dim * policy["n_obs_steps"],
            diffusion_step_embed_dim=policy["diffusion_step_embed_dim"],
            down_dims=policy["down_dims"],
            kernel_size=policy["kernel_size"],
            n_groups=policy["n_groups"],
            cond_predict_scale=policy["cond_predict_scale"],
        ).eval()
        hash_parameters("obs_encoder.", encoder)
        hash_parameters("model.", unet)
        params = normalizer(policy, rng, name)
        state = OrderedDict()
        state["_dummy_variable"] = torch.zeros(0)
        for k, v in encoder.state_dict().items():
            state[f"obs_encoder.{k}"] = v
        for k, v in unet.state_dict().items():
            state[f"model.{k}"] = v
        state["mask_generator._dummy_variable"] = torch.zeros(0)
        state.update(flat_normalizer(params))

        out = OUT / f"dp-{name}"
        shutil.rmtree(out, ignore_errors=True)
        out.mkdir(parents=True)
        with tempfile.TemporaryDirectory() as tmp:
            ckpt = pathlib.Path(tmp) / "latest.ckpt"
            payload = {
                "cfg": OmegaConf.create(cfg),
                "state_dicts": {"model": state, "ema_model": state, "optimizer": {}},
                "pickles": {"global_step": dill.dumps(1000), "epoch": dill.dumps(10)},
            }
            torch.save(payload, ckpt, pickle_module=dill)
            export = pathlib.Path(tmp) / "export"
            subprocess.run(
                [sys.executable, str(HERE.parent / "export_diffusion_policy.py"), str(ckpt), str(export)],
                check=True,
            )
            shutil.copy(export / "config.json", out / "config.json")
            exported = load_file(str(export / "model.safetensors"))

        # Split the export into hashed weights, aliases of them and the rest (committed).
        hashed, aliases, rest = {}, {}, {}
        by_value = {}
        for key, tensor in exported.items():
            if tensor.dtype == torch.float32 and tensor.numel() > 0 and not key.startswith("normalizer."):
                expected = torch.from_numpy(hash_weights.value(key, tuple(tensor.shape)))
                if torch.equal(tensor, expected):
                    hashed[key] = list(tensor.shape)
                    by_value[key] = tensor
                    continue
            rest[key] = tensor
        for key in list(rest):
            for canonical, tensor in by_value.items():
                if rest[key].shape == tensor.shape and rest[key].dtype == tensor.dtype and torch.equal(rest[key], tensor):
                    aliases[key] = canonical
                    del rest[key]
                    break
        save_file({k: v.contiguous() for k, v in rest.items()}, str(out / "rest.safetensors"))

        # DP's predict_action on one batch.
        to = policy["n_obs_steps"]
        cameras = [k for k, a in meta["obs"].items() if a.get("type", "low_dim") == "rgb"]
        lows = [k for k, a in meta["obs"].items() if a.get("type", "low_dim") != "rgb"]
        size = meta["obs"][cameras[0]]["shape"][1:]
        images = rng.integers(0, 256, (len(cameras), BATCH, to, 3, *size), dtype=np.uint8)
        lowdim = {k: rng.uniform(-1.0, 1.0, (BATCH, to, meta["obs"][k]["shape"][0])).astype(np.float32) for k in lows}
        obs = {k: torch.from_numpy(images[i]).float() / 255 for i, k in enumerate(cameras)}
        obs.update({k: torch.from_numpy(v) for k, v in lowdim.items()})

        def normalize(key, x):
            scale = torch.from_numpy(params[key]["scale"])
            offset = torch.from_numpy(params[key]["offset"])
            if x.dim() == 5 and scale.numel() == 3:  # per channel of (B, To, C, H, W)
                scale, offset = scale.view(3, 1, 1), offset.view(3, 1, 1)
            return x * scale + offset

        with torch.no_grad():
            nobs = {k: normalize(k, v) for k, v in obs.items()}
            this = {k: v[:, :to].reshape(-1, *v.shape[2:]) for k, v in nobs.items()}
            for k in cameras:  # eval_fixed_crop: DP's CropRandomizer centre-crops at eval
                this[k] = TVF.center_crop(this[k], policy["crop_shape"])
            features = encoder(this)
            cond = features.reshape(BATCH, -1)

            sched = scheduler(policy["noise_scheduler"])
            sched.set_timesteps(policy["num_inference_steps"])
            x_t = torch.from_numpy(rng.standard_normal((BATCH, policy["horizon"], action_dim)).astype(np.float32))
            first_t = int(sched.timesteps[0])
            first_output = unet(x_t, torch.full((BATCH,), first_t, dtype=torch.long), global_cond=cond)

            recorded = []
            draw = scheduling_ddpm.randn_tensor

            def recording(*args, **kwargs):
                noise = draw(*args, **kwargs)
                recorded.append(noise.clone())
                return noise

            scheduling_ddpm.randn_tensor = recording
            trajectory = x_t.clone()
            for t in sched.timesteps:
                model_output = unet(trajectory, t, global_cond=cond)
                trajectory = sched.step(model_output, t, trajectory).prev_sample
            scheduling_ddpm.randn_tensor = draw
            scale = torch.from_numpy(params["action"]["scale"])
            offset = torch.from_numpy(params["action"]["offset"])
            action_pred = (trajectory - offset) / scale
            action = action_pred[:, to - 1 : to - 1 + policy["n_action_steps"]]

        steps = len(sched.timesteps)
        if recorded:  # DDPM adds noise at every step but the last (t = 0)
            assert len(recorded) == steps - 1, (len(recorded), steps)
            recorded.append(torch.zeros_like(recorded[0]))
        state_in = np.concatenate([lowdim[k] for k in lows], axis=-1)
        tensors = {
            "images": torch.from_numpy(np.ascontiguousarray(images)),
            "state": torch.from_numpy(state_in),
            "noise_initial": x_t,
            "global_cond": cond.contiguous(),
            "first_unet_output": first_output.contiguous(),
            "action_pred": action_pred.contiguous(),
            "action": action.contiguous(),
        }
        if recorded:
            tensors["noise_steps"] = torch.stack(recorded).contiguous()
        metadata = {
            "weights": json.dumps(hashed),
            "aliases": json.dumps(aliases),
            "first_timestep": str(first_t),
            "cameras": json.dumps(cameras),
            "state_keys": json.dumps(lows),
            # The condition's blocks per step, in DP's order (serde_json reads objects sorted).
            "condition": json.dumps(
                [[k, 64 if a.get("type", "low_dim") == "rgb" else a["shape"][0]] for k, a in meta["obs"].items()]
            ),
            "exported_keys": str(len(exported)),
        }
        save_file(tensors, str(out / "expected.safetensors"), metadata=metadata)
        print(
            f"{out}: {len(exported)} exported tensors ({len(hashed)} hashed, {len(aliases)} aliases, "
            f"{len(rest)} committed), {steps} sampling steps, chunk {tuple(action_pred.shape)}"
        )


if __name__ == "__main__":
    main()
