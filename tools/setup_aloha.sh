#!/usr/bin/env bash
# Installs the MuJoCo models of LeRobot's ALOHA simulation tasks (two ViperX 300 arms, the
# transfer-cube and insertion scenes and their end-effector variants) from the PyPI wheel
# `gym-aloha==0.1.5` (Apache-2.0; never from GitHub, never committed) into
# .aloha/gym_aloha-0.1.5/assets of this checkout, the wheel's sha256 checked. Idempotent.
# tools/setup.sh runs it; sp_sim::aloha reads the folder (or $STEREOPOLICY_ALOHA_ASSETS).
set -euo pipefail

VERSION=0.1.5
SHA256=1794dd9a1146268a9b56f4a4931bcba69ca27714c2ac9ac146e471801bf0c7b3
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
TARGET="$ROOT/.aloha/gym_aloha-$VERSION/assets"

if [ -f "$TARGET/bimanual_viperx_insertion.xml" ]; then exit 0; fi
python="$(command -v python3 || true)"
if [ -z "$python" ]; then
    echo "setup_aloha: python3 with pip is needed to fetch gym-aloha==$VERSION from PyPI" >&2
    exit 1
fi
tmp="$(mktemp -d)"
trap 'rm -rf "$tmp"' EXIT
echo "setup_aloha: fetching gym-aloha==$VERSION from PyPI"
"$python" -m pip download --quiet --no-deps --only-binary=:all: "gym-aloha==$VERSION" -d "$tmp"
wheel="$tmp/gym_aloha-$VERSION-py3-none-any.whl"
echo "$SHA256  $wheel" | sha256sum --check --quiet - || {
    echo "setup_aloha: $wheel does not have the sha256 this script pins ($SHA256)" >&2
    exit 1
}
"$python" - "$wheel" "$tmp/assets" <<'PY'
import pathlib, sys, zipfile
wheel, out = sys.argv[1:]
pathlib.Path(out).mkdir(parents=True)
with zipfile.ZipFile(wheel) as z:
    for name in z.namelist():
        if name.startswith("gym_aloha/assets/") and not name.endswith("/"):
            path = pathlib.Path(out) / pathlib.Path(name).name
            path.write_bytes(z.read(name))
PY
mkdir -p "$(dirname "$TARGET")"
# Atomic: a half-extracted folder never sits under its final name.
rm -rf "$TARGET.partial"
mv "$tmp/assets" "$TARGET.partial"
mv "$TARGET.partial" "$TARGET"
echo "setup_aloha: $TARGET"
