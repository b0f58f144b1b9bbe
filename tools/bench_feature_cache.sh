#!/usr/bin/env bash
# Training samples/s with a frozen ViT trunk (DINOv2 ViT-S/14 at 224 px, `--vit-role tokens`),
# without the frozen-feature cache, with it from empty, and with it read from the file the run
# before kept beside the dataset: pick-place, 4 demonstrations, 64x64, crop = image (no
# augmentation), 24 steps of batch 8, cpu-small; random weights under DINOv2's key names (the
# speed does not depend on their values). The runs without the cache and from the file are
# repeated REPEATS times (default 3) and their median printed.
#
#   tools/bench_feature_cache.sh [STEREOPOLICY] [WORKDIR]
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
BIN="$(realpath "${1:-$ROOT/target/release/stereopolicy}")"
WORK="${2:-$(mktemp -d /tmp/feature-cache-XXXX)}"
REPEATS="${REPEATS:-3}"
mkdir -p "$WORK" && cd "$WORK"
echo "feature cache bench in $WORK ($("$BIN" --version 2>/dev/null || echo "$BIN"); $(grep -m1 'model name' /proc/cpuinfo | cut -d: -f2 | xargs), $(nproc) cores)"

rm -rf data runs && mkdir runs
"$BIN" collect --task pick-place --episodes 4 --out data/pp4 >/dev/null
python3 "$ROOT/tools/random_weights.py" "$ROOT/crates/vision/tests/fixtures/backbones.safetensors" \
    dinov2-hf dinov2-vits14.safetensors >/dev/null
# The recipe of this dataset and backbone, then the crop set to the whole image.
"$BIN" train --dataset data/pp4 --backbone dinov2-vits14 --vit-role tokens \
    --backbone-weights dinov2-vits14.safetensors --steps 1 --batch-size 8 --out runs/probe >/dev/null 2>&1
python3 - <<'PY'
import re
s = open('runs/probe/recipe.toml').read()
s, n = re.subn(r'crop_size = \[\s*\d+,\s*\d+,\s*\]', 'crop_size = [64, 64]', s)
assert n == 1, 'one crop_size in the recipe'
open('cache-on.toml', 'w').write(s)
off, n = re.subn(r'cache_mib = \d+', 'cache_mib = 0', s)
assert n == 1, 'one cache_mib (the trunk) in the recipe'
open('cache-off.toml', 'w').write(off)
PY

rate() {  # recipe, run name -> samples/s
    "$BIN" train --config "$1" --steps 24 --batch-size 8 --out "runs/$2" >"runs/$2.log" 2>&1
    printf '%.2f' "$(grep -h '"samples_per_sec"' "runs/$2.log" | tail -1 | sed 's/[^0-9.]//g')"
}
median() { printf '%s\n' "$@" | sort -g | awk '{a[NR]=$1} END {print a[int((NR+1)/2)]}'; }
rm -rf data/pp4/.stereopolicy-features
cold=$(rate cache-on.toml cold)
kept=$(grep -h 'images kept' runs/cold.log | sed 's/.*: //')
off=(); file=()
for i in $(seq "$REPEATS"); do
    off+=("$(rate cache-off.toml "off-$i")")
    file+=("$(rate cache-on.toml "file-$i")")
done
echo "| run | samples/s (median) | runs |"
echo "|---|---|---|"
echo "| no cache (cache_mib = 0) | $(median "${off[@]}") | ${off[*]} |"
echo "| cache, empty at the start ($kept) | $cold | $cold |"
echo "| cache read from the earlier run's file | $(median "${file[@]}") | ${file[*]} |"
