"""Writes the LeRobot video datasets of crates/data/tests/lerobot_video.rs with LeRobot's own writer.

LeRobot 0.4.4 (`LeRobotDataset.create(..., use_videos=True)`, `add_frame`, `save_episode`,
`finalize`) encodes each camera through PyAV 15.1 (its bundled FFmpeg): `lerobot-av1` with
LeRobot's default libsvtav1, `lerobot-h264` with `vcodec="h264"`. Each dataset: two stereo
cameras `observation.images.front_left` / `_right` of 64x64, 3 episodes of 6, 9 and 7 frames at
10 fps (so the second and third episodes start inside the files), a 3-D state and 2-D action.
Every frame is a smooth picture that encodes its episode and frame (see `picture`), so the test
checks that each row got the right frame, not only a frame. `expected.json` holds the pictures'
parameters and the per-episode `from_timestamp` LeRobot recorded.

Run from the repository root (lerobot 0.4.4 needs Python 3.11 here; tools/check_lerobot.sh makes
the same venv):
    python3 -m venv .venv-lerobot && .venv-lerobot/bin/pip install lerobot==0.4.4
    .venv-lerobot/bin/python tools/golden/make_lerobot_video_fixtures.py
"""

import json
import pathlib
import shutil

import numpy as np
from lerobot.datasets.lerobot_dataset import LeRobotDataset

OUT = pathlib.Path("crates/data/tests/fixtures")
LENGTHS = [6, 9, 7]
SIZE = 64


def picture(episode: int, frame: int, side: int) -> np.ndarray:
    """A smooth (64, 64, 3) uint8 picture: red ramps along x, green along y, blue is a flat
    level that codes (episode, frame, side) in steps of 8 (far larger than codec error)."""
    y, x = np.mgrid[0:SIZE, 0:SIZE]
    level = 16 + 8 * ((episode * 10 + frame) * 2 + side) % 224
    rgb = np.stack([x * 3, y * 3, np.full_like(x, level)], axis=-1)
    return rgb.astype(np.uint8)


def write(name: str, vcodec: str) -> dict:
    root = OUT / name
    shutil.rmtree(root, ignore_errors=True)
    features = {
        "observation.images.front_left": {"dtype": "video", "shape": (SIZE, SIZE, 3), "names": ["height", "width", "channels"]},
        "observation.images.front_right": {"dtype": "video", "shape": (SIZE, SIZE, 3), "names": ["height", "width", "channels"]},
        "observation.state": {"dtype": "float32", "shape": (3,), "names": ["x", "y", "z"]},
        "action": {"dtype": "float32", "shape": (2,), "names": ["a", "b"]},
    }
    ds = LeRobotDataset.create(
        repo_id=f"stereopolicy/{name}", fps=10, features=features, root=root, robot_type="test", use_videos=True, vcodec=vcodec
    )
    for e, length in enumerate(LENGTHS):
        for t in range(length):
            ds.add_frame(
                {
                    "observation.images.front_left": picture(e, t, 0),
                    "observation.images.front_right": picture(e, t, 1),
                    "observation.state": np.array([e, t, 0.5], dtype=np.float32),
                    "action": np.array([t * 0.1, -e], dtype=np.float32),
                    "task": "reach" if e % 2 == 0 else "pick",
                }
            )
        ds.save_episode()
    ds.finalize()
    import pyarrow.parquet as pq

    episodes = pq.read_table(next((root / "meta/episodes").rglob("*.parquet"))).to_pydict()
    key = "observation.images.front_left"
    return {
        "lengths": LENGTHS,
        "from_timestamp": episodes[f"videos/{key}/from_timestamp"],
        "file_index": episodes[f"videos/{key}/file_index"],
    }


def main():
    expected = {name: write(name, codec) for name, codec in [("lerobot-av1", "libsvtav1"), ("lerobot-h264", "h264")]}
    (OUT / "lerobot-video-expected.json").write_text(json.dumps(expected, indent=1) + "\n")
    print(json.dumps(expected))


if __name__ == "__main__":
    main()
