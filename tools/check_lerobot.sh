#!/usr/bin/env bash
# Checks that LeRobot's own loader reads a dataset `stereopolicy collect` writes (left/right
# pairs, depth, delta_timestamps). Builds a venv with the real `lerobot` package from PyPI in
# .venv-lerobot (once), collects 3 `reach` episodes with depth, loads them with
# lerobot.datasets.lerobot_dataset.LeRobotDataset and prints what it read. Needs network for the
# first run (PyPI only). LeRobot 0.6 needs Python >= 3.12; on Python 3.11 the newest release is
# 0.4.x, which reads the same v3.0 layout. CI runs this when STEREOPOLICY_CHECK_LEROBOT=1.
#   tools/check_lerobot.sh [path/to/stereopolicy]
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
BIN="${1:-$ROOT/target/release/stereopolicy}"
VENV="$ROOT/.venv-lerobot"
PYTHON="${PYTHON:-python3}"
VERSION="$("$PYTHON" -c 'import sys; print("0.6.1" if sys.version_info >= (3, 12) else "0.4.4")')"
if [ ! -x "$VENV/bin/python" ] || ! "$VENV/bin/python" -c "import lerobot" 2>/dev/null; then
    "$PYTHON" -m venv "$VENV"
    "$VENV/bin/pip" install --quiet --upgrade pip
    "$VENV/bin/pip" install --quiet "lerobot==$VERSION"
fi
DATA="$(mktemp -d)/reach"
trap 'rm -rf "$(dirname "$DATA")"' EXIT
"$BIN" collect --episodes 3 --depth --out "$DATA" >/dev/null
HF_HUB_OFFLINE=1 HF_DATASETS_OFFLINE=1 "$VENV/bin/python" - "$DATA" <<'PY'
import sys
import lerobot
from lerobot.datasets.lerobot_dataset import LeRobotDataset

root = sys.argv[1]
fps = 10
delta = {
    "observation.images.front_left": [-1 / fps, 0.0],
    "observation.images.front_right": [-1 / fps, 0.0],
    "observation.state": [-1 / fps, 0.0],
    "action": [i / fps for i in range(16)],
}
ds = LeRobotDataset("local/reach", root=root, delta_timestamps=delta)
item = ds[5]
print(f"lerobot {lerobot.__version__ if hasattr(lerobot, '__version__') else '?'}: "
      f"{ds.num_episodes} episodes, {ds.num_frames} frames, fps {ds.fps}")
for key in sorted(item):
    value = item[key]
    shape = tuple(value.shape) if hasattr(value, "shape") else value
    print(f"  {key}: {shape}")
assert tuple(item["observation.images.front_left"].shape) == (2, 3, 64, 64)
assert tuple(item["observation.images.front_right"].shape) == (2, 3, 64, 64)
assert tuple(item["action"].shape) == (16, 10)
assert "observation.depth.front_left" in item
assert isinstance(item["task"], str) and item["task"], item["task"]
print("LeRobot reads the stereo pairs, depth and delta_timestamps of a collected dataset")
PY

# A video dataset (`collect --video`, AV1 as LeRobot writes it): LeRobot decodes every frame,
# the last of each episode included.
VIDEO="$(dirname "$DATA")/reach-video"
"$BIN" collect --episodes 3 --video --out "$VIDEO" >/dev/null 2>&1
HF_HUB_OFFLINE=1 HF_DATASETS_OFFLINE=1 "$VENV/bin/python" - "$VIDEO" <<'PY'
import sys
from lerobot.datasets.lerobot_dataset import LeRobotDataset

ds = LeRobotDataset("local/reach-video", root=sys.argv[1])
for i in range(len(ds)):
    item = ds[i]
    assert tuple(item["observation.images.front_left"].shape) == (3, 64, 64), i
    assert tuple(item["observation.images.front_right"].shape) == (3, 64, 64), i
print(f"LeRobot decodes all {len(ds)} frames of a collected AV1 video dataset")
PY
