"""Writes the robomimic HDF5 files of crates/data/tests/robomimic.rs with h5py, in robomimic's
layout (robomimic 0.3: data/demo_N/{actions, obs/<key>}, data.attrs env_args JSON, mask/<filter>;
images uint8 (T, H, W, 3), gzip-compressed, upright: robomimic's dataset_states_to_obs stores the
observations of EnvRobosuite.get_observation, which flips robosuite's renders with di[k][::-1]).

- robomimic-stereo.hdf5: demos demo_0, demo_1, demo_10 (lengths 5, 4, 6; read in numeric order),
  a stereo pair agentview_left_image / agentview_right_image of 16x24 and a monocular
  robot0_eye_in_hand_image, the three low-dim state keys, 7-D actions. Pixel (row r, column c)
  of frame t of demo d, side s holds [r * 4, c * 4, 10 * d_index + 3 * t + s] *as seen upright*,
  so the test knows which way up the reader put it.
- robomimic-nan.hdf5: the same with a NaN in demo_1's actions (row 2, dimension 3).
- robomimic-no-eef.hdf5: demo_1 lacks obs/robot0_eef_pos.

Run from the repository root:
    python3 -m venv /tmp/venv-h5 && /tmp/venv-h5/bin/pip install h5py==3.12.1 numpy
    /tmp/venv-h5/bin/python tools/golden/make_robomimic_fixtures.py
"""

import json
import pathlib

import h5py
import numpy as np

OUT = pathlib.Path("crates/data/tests/fixtures")
DEMOS = [("demo_0", 5), ("demo_1", 4), ("demo_10", 6)]
H, W = 16, 24


def upright(d: int, t: int, s: int) -> np.ndarray:
    r, c = np.mgrid[0:H, 0:W]
    return np.stack([r * 4, c * 4, np.full_like(r, 10 * d + 3 * t + s)], axis=-1).astype(np.uint8)


def write(name: str, nan: bool = False, drop_eef: bool = False):
    with h5py.File(OUT / name, "w") as f:
        data = f.create_group("data")
        data.attrs["total"] = sum(n for _, n in DEMOS)
        data.attrs["env_args"] = json.dumps(
            {"env_name": "Lift", "type": 1, "env_kwargs": {"control_freq": 20, "robots": ["Panda"], "camera_heights": H}}
        )
        for d, (demo, n) in enumerate(DEMOS):
            g = data.create_group(demo)
            g.attrs["num_samples"] = n
            actions = np.stack([np.linspace(-1, 1, 7) * (t + 1) / n + d for t in range(n)]).astype(np.float64)
            if nan and demo == "demo_1":
                actions[2, 3] = np.nan
            g.create_dataset("actions", data=actions)
            g.create_dataset("rewards", data=np.zeros(n))
            g.create_dataset("dones", data=np.eye(1, n, n - 1)[0])
            obs = g.create_group("obs")
            for s, key in enumerate(["agentview_left_image", "agentview_right_image"]):
                frames = np.stack([upright(d, t, s) for t in range(n)])  # stored upright, as robomimic does
                obs.create_dataset(key, data=frames, compression="gzip")
            obs.create_dataset("robot0_eye_in_hand_image", data=np.zeros((n, H, W, 3), np.uint8), compression="gzip")
            if not (drop_eef and demo == "demo_1"):
                obs.create_dataset("robot0_eef_pos", data=np.stack([[d, t, 0.5] for t in range(n)]).astype(np.float64))
            obs.create_dataset("robot0_eef_quat", data=np.tile([0.0, 0.0, 0.0, 1.0], (n, 1)))
            obs.create_dataset("robot0_gripper_qpos", data=np.tile([0.04, -0.04], (n, 1)))
        f.create_group("mask").create_dataset("train", data=np.array([b"demo_0", b"demo_10"]))


def main():
    write("robomimic-stereo.hdf5")
    write("robomimic-nan.hdf5", nan=True)
    write("robomimic-no-eef.hdf5", drop_eef=True)


if __name__ == "__main__":
    main()
