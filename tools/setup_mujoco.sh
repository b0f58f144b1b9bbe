#!/usr/bin/env bash
# Installs the MuJoCo 3.17.0 C library that mujoco-rs =7.0.0 links against, from the PyPI wheel
# `mujoco==3.17.0` (never from GitHub), into .mujoco/lib of this checkout. Idempotent: does
# nothing when the library is already there. Also installs the Debian packages for offscreen
# EGL rendering (Mesa on the CPU) when run as root and they are missing.
set -euo pipefail

VERSION=3.17.0
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
LIB_DIR="$ROOT/.mujoco/lib"
SO="libmujoco.so.$VERSION"

install_debian_packages() {
    local missing=()
    for pkg in libegl1 libegl-mesa0 libgl1-mesa-dri; do
        dpkg-query -W -f='${Status}' "$pkg" 2>/dev/null | grep -q "install ok installed" || missing+=("$pkg")
    done
    if [ ${#missing[@]} -eq 0 ]; then return; fi
    if [ "$(id -u)" -ne 0 ] || ! command -v apt-get >/dev/null; then
        echo "setup_mujoco: missing ${missing[*]} (needed for rendering); install them with apt-get" >&2
        return
    fi
    echo "setup_mujoco: installing ${missing[*]}"
    DEBIAN_FRONTEND=noninteractive apt-get update -qq
    DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends "${missing[@]}" >/dev/null
}

install_library() {
    if [ -f "$LIB_DIR/$SO" ] && [ -L "$LIB_DIR/libmujoco.so" ]; then return; fi
    local python
    python="$(command -v python3 || true)"
    if [ -z "$python" ]; then
        echo "setup_mujoco: python3 with pip is needed to fetch the mujoco==$VERSION wheel from PyPI" >&2
        exit 1
    fi
    local tmp
    tmp="$(mktemp -d)"
    trap 'rm -rf "$tmp"' RETURN
    echo "setup_mujoco: fetching mujoco==$VERSION from PyPI"
    "$python" -m pip download --quiet --no-deps --only-binary=:all: \
        --platform manylinux_2_28_x86_64 --python-version 3.11 \
        "mujoco==$VERSION" -d "$tmp"
    local wheel
    wheel="$(ls "$tmp"/mujoco-"$VERSION"-*.whl)"
    "$python" - "$wheel" "$tmp" "$SO" <<'PY'
import sys, zipfile
wheel, out, so = sys.argv[1:]
with zipfile.ZipFile(wheel) as z:
    z.extract(f"mujoco/{so}", out)
PY
    mkdir -p "$LIB_DIR"
    # Atomic: a half-copied library never sits under its final name.
    cp "$tmp/mujoco/$SO" "$LIB_DIR/$SO.partial"
    mv "$LIB_DIR/$SO.partial" "$LIB_DIR/$SO"
    ln -sfn "$SO" "$LIB_DIR/libmujoco.so"
    echo "setup_mujoco: $LIB_DIR/$SO"
}

install_debian_packages
install_library
