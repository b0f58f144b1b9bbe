#!/usr/bin/env bash
# Installs the MuJoCo 3.17.0 C library that mujoco-rs =7.0.0 links against, from the PyPI wheel
# `mujoco==3.17.0` (never from GitHub), into .mujoco/lib of this checkout. Idempotent: does
# nothing when the library is already there. tools/setup.sh runs it after the Debian packages.
set -euo pipefail

VERSION=3.17.0
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
LIB_DIR="$ROOT/.mujoco/lib"
SO="libmujoco.so.$VERSION"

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

install_library
