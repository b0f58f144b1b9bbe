#!/usr/bin/env bash
# One setup step for building, testing and running on Debian (idempotent; what is already there
# is left alone):
# - Debian packages, when run as root: offscreen EGL rendering on the CPU (libegl1 libegl-mesa0
#   libgl1-mesa-dri); FFmpeg 5.1's development libraries for LeRobot video datasets (the `video`
#   feature: libavcodec-dev libavformat-dev libavutil-dev libswscale-dev, and libclang-dev +
#   pkg-config for the bindings' build script); HDF5 1.10 for robomimic files (the `robomimic`
#   feature: libhdf5-dev);
# - MuJoCo 3.17.0 from its PyPI wheel into .mujoco/lib (tools/setup_mujoco.sh).
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"

PACKAGES=(
    libegl1 libegl-mesa0 libgl1-mesa-dri
    libavcodec-dev libavformat-dev libavutil-dev libswscale-dev libclang-dev pkg-config
    libhdf5-dev
)

missing=()
for pkg in "${PACKAGES[@]}"; do
    dpkg-query -W -f='${Status}' "$pkg" 2>/dev/null | grep -q "install ok installed" || missing+=("$pkg")
done
if [ ${#missing[@]} -gt 0 ]; then
    if [ "$(id -u)" -ne 0 ] || ! command -v apt-get >/dev/null; then
        echo "setup: missing Debian packages ${missing[*]}; install them with apt-get (as root)" >&2
        exit 1
    fi
    echo "setup: installing ${missing[*]}"
    DEBIAN_FRONTEND=noninteractive apt-get update -qq
    DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends "${missing[@]}" >/dev/null
fi

"$ROOT/tools/setup_mujoco.sh"
"$ROOT/tools/setup_aloha.sh"
