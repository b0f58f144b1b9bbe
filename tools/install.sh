#!/usr/bin/env bash
# Installs stereopolicy for use outside this checkout, into PREFIX (default ~/.local):
#   PREFIX/bin/stereopolicy              the binary (cargo install --locked)
#   PREFIX/lib/libmujoco.so*             MuJoCo 3.17.0 from .mujoco/lib (tools/setup_mujoco.sh)
#   PREFIX/share/stereopolicy/bench      the PyTorch peer that `bench --pytorch` runs (and the
#                                        reference modules it imports, in ../tools/golden)
# FEATURES adds cargo features (FEATURES=rerun for `stereopolicy view` and `eval --rrd`).
# The installed binary finds MuJoCo in PREFIX/lib (its rpath is set to $ORIGIN/../lib with
# patchelf, replacing the build tree's) or, failing that, through LD_LIBRARY_PATH.
set -euo pipefail

ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
PREFIX="${1:-$HOME/.local}"
mkdir -p "$PREFIX"
PREFIX="$(cd "$PREFIX" && pwd)"

"$ROOT/tools/setup.sh"
if ! command -v patchelf >/dev/null; then
    if [ "$(id -u)" -eq 0 ] && command -v apt-get >/dev/null; then
        echo "install: installing patchelf"
        DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends patchelf >/dev/null
    else
        echo "install: patchelf is needed (apt-get install patchelf)" >&2
        exit 1
    fi
fi

cd "$ROOT"
cargo install --locked --path crates/cli --root "$PREFIX" --force ${FEATURES:+--features "$FEATURES"}
mkdir -p "$PREFIX/lib" "$PREFIX/share/stereopolicy/bench" "$PREFIX/share/stereopolicy/tools/golden"
cp -P .mujoco/lib/libmujoco.so* "$PREFIX/lib/"
patchelf --set-rpath '$ORIGIN/../lib' "$PREFIX/bin/stereopolicy"
cp bench/*.py "$PREFIX/share/stereopolicy/bench/"
# The reference modules the peer imports (from ../tools/golden relative to itself).
cp tools/golden/reference_*.py "$PREFIX/share/stereopolicy/tools/golden/"
echo "installed $PREFIX/bin/stereopolicy (MuJoCo in $PREFIX/lib, the PyTorch peer in $PREFIX/share/stereopolicy/bench)"
