#!/usr/bin/env bash
# Issue 25, session 15: hang at the 9 cm baseline (r = 0.11) against RGB-DP on the same data, then
# pick-place RGB-DP at 9 cm, then hang at 6 cm for both. Demo recipe, dev seeds (offset 5000).
set -u
B=/var/tmp/exp/s15/stereopolicy-bin
E=/var/tmp/exp/s15
run() { # dataset name extra-toml task [variant] [eval-args]
  local data=$1 name=$2 extra=$3 task=$4 variant=${5:-stereo} evalargs=${6:-} out=$E/$2
  [ -f "$out/eval/results.json" ] && return 0
  mkdir -p "$out"
  printf 'dataset = "%s"\npreset = "cpu-small"\n[policy.encoder]\nvariant = "%s"\n%b\n' "$data" "$variant" "$extra" > "$out.toml"
  if [ -d "$out/state" ]; then r=--resume; else r=; fi
  $B train --config "$out.toml" --task "$task" --prediction sample --out "$out" $r >> "$out.log" 2>&1 || { echo "train $name failed"; return 1; }
  $B eval --checkpoint "$out/checkpoint" --task "$task" --episodes 50 --seed 5000 $evalargs --out "$out/eval" >> "$out.log" 2>&1 || echo "eval $name failed"
  echo "$(date +%T) $name: $(grep success "$out.log" | tail -1)"
}
collect() { # task out extra-args...
  local task=$1 out=$2; shift 2
  [ -f $out/meta/info.json ] || $B collect --task $task --episodes 1000 --out $out "$@" > $out.collect.log 2>&1
}
collect hang $E/hang-b09 --baseline-m 0.09
run $E/hang-b09 hang-b09-c5 '' hang stereo '--baseline-m 0.09'
run $E/hang-b09 hang-b09-rgb '' hang rgb '--baseline-m 0.09'
collect pick-place $E/pick-place-b09 --baseline-m 0.09
run $E/pick-place-b09 pick-place-b09-rgb '' pick-place rgb '--baseline-m 0.09'
collect hang $E/hang-1000
run $E/hang-1000 hang-c5 '' hang
run $E/hang-1000 hang-rgb '' hang rgb
