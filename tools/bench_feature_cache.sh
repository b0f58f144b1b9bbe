#!/usr/bin/env bash
# Training samples/s with a frozen network whose features are cached: a ViT trunk (DINOv2
# ViT-S/14 at 224 px, `--vit-role tokens`; NETWORK=vit, the default) or a frozen pretrained
# ResNet18 (`--freeze-backbone`; NETWORK=cnn), without the cache, with it from empty, and with
# it read from the file the run before kept beside the dataset: pick-place, 4 demonstrations,
# 64x64, crop = image (no augmentation), 24 steps of batch 8, cpu-small; random weights under the
# publisher's key names (the speed does not depend on their values). The runs without the cache
# and from the file are repeated REPEATS times (default 3) and their median printed.
#
#   [NETWORK=vit|cnn] tools/bench_feature_cache.sh [STEREOPOLICY] [WORKDIR]
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
BIN="$(realpath "${1:-$ROOT/target/release/stereopolicy}")"
WORK="${2:-$(mktemp -d /tmp/feature-cache-XXXX)}"
REPEATS="${REPEATS:-3}"
case "${NETWORK:-vit}" in
    vit) CASE=dinov2-hf; FLAGS=(--backbone dinov2-vits14 --vit-role tokens); KEY=cache_mib ;;
    cnn) CASE=resnet18; FLAGS=(--backbone resnet18 --freeze-backbone); KEY=cnn_cache_mib ;;
    *) echo "NETWORK is vit or cnn" >&2; exit 2 ;;
esac
mkdir -p "$WORK" && cd "$WORK"
echo "feature cache bench in $WORK ($("$BIN" --version 2>/dev/null || echo "$BIN"); $(grep -m1 'model name' /proc/cpuinfo | cut -d: -f2 | xargs), $(nproc) cores)"

rm -rf data runs && mkdir runs
"$BIN" collect --task pick-place --episodes 4 --out data/pp4 >/dev/null
python3 "$ROOT/tools/random_weights.py" "$ROOT/crates/vision/tests/fixtures/backbones.safetensors" \
    "$CASE" weights.safetensors >/dev/null
# The recipe of this dataset and network, then the crop set to the whole image.
"$BIN" train --dataset data/pp4 "${FLAGS[@]}" --backbone-weights weights.safetensors --steps 1 \
    --batch-size 8 --out runs/probe >/dev/null 2>&1
KEY="$KEY" python3 - <<'PY'
import os, re
key = os.environ['KEY']
s = open('runs/probe/recipe.toml').read()
s, n = re.subn(r'crop_size = \[\s*\d+,\s*\d+,\s*\]', 'crop_size = [64, 64]', s)
assert n == 1, 'one crop_size in the recipe'
open('cache-on.toml', 'w').write(s)
if key == 'cache_mib':
    off, n = re.subn(r'\ncache_mib = \d+', '\ncache_mib = 0', s)
else:  # the CNN's budget is unset in the recipe: set it under [policy.encoder]
    off, n = re.subn(r'\nfreeze_backbone = true\n', '\nfreeze_backbone = true\ncnn_cache_mib = 0\n', s)
assert n == 1, f'one {key} in the recipe'
open('cache-off.toml', 'w').write(off)
PY

rate() {  # recipe, run name -> samples/s
    "$BIN" train --config "$1" --steps 24 --batch-size 8 --out "runs/$2" >"runs/$2.log" 2>&1
    printf '%.2f' "$(grep -h '"samples_per_sec"' "runs/$2.log" | tail -1 | sed 's/[^0-9.]//g')"
}
median() { printf '%s\n' "$@" | sort -g | awk '{a[NR]=$1} END {print a[int((NR+1)/2)]}'; }
rm -rf data/pp4/.stereopolicy-features  # the file the cold run writes
cold=$(rate cache-on.toml cold)
kept=$(grep -h 'images kept' runs/cold.log | sed 's/.*: //')
off=(); file=()
for i in $(seq "$REPEATS"); do
    off+=("$(rate cache-off.toml "off-$i")")
    file+=("$(rate cache-on.toml "file-$i")")
done
echo "| run | samples/s (median) | runs |"
echo "|---|---|---|"
echo "| no cache ($KEY = 0) | $(median "${off[@]}") | ${off[*]} |"
echo "| cache, empty at the start ($kept) | $cold | $cold |"
echo "| cache read from the earlier run's file | $(median "${file[@]}") | ${file[*]} |"
