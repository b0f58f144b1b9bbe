#!/usr/bin/env bash
# Issue 25, session 13: every run of the report, in the order they ran (the session ran them
# from three queues with this run() function; the collects are those of `collect` below).
# Each run: train (demo's recipe) on a 1000-demo dataset, eval 50 episodes on dev seeds (offset 5000).
set -u
B=/var/tmp/exp/kp/stereopolicy-bin
E=/var/tmp/exp/kp
run() { # task name extra-toml [variant]
  local task=$1 name=$2 extra=$3 variant=${4:-stereo} out=$E/$1-$2
  [ -f "$out/eval/results.json" ] && return 0
  mkdir -p "$out"
  printf 'dataset = "/var/tmp/exp/%s-1000"\npreset = "cpu-small"\n[policy.encoder]\nvariant = "%s"\n%b\n' "$task" "$variant" "$extra" > "$out.toml"
  if [ -d "$out/state" ]; then r=--resume; else r=; fi
  $B train --config "$out.toml" --task "$task" --prediction sample --out "$out" $r >> "$out.log" 2>&1 || { echo "train $task $name failed"; return 1; }
  $B eval --checkpoint "$out/checkpoint" --task "$task" --episodes 50 --seed 5000 --out "$out/eval" >> "$out.log" 2>&1 || echo "eval $task $name failed"
  echo "$(date +%T) $task $name: $(grep success "$out.log" | tail -1)"
}
collect() { # task
  [ -f /var/tmp/exp/$1-1000/meta/info.json ] || $B collect --task $1 --episodes 1000 --out /var/tmp/exp/$1-1000 > $E/collect-$1.log 2>&1
}
collect reach
run reach c5 ''
run reach c3 'keypoint_stage = "c3"'
run reach c5-drop50 'keypoint_drop = 0.5'
collect pick-place
run pick-place c5 ''
run pick-place c5-drop50 'keypoint_drop = 0.5'
run reach c5-drop15 'keypoint_drop = 0.15'
run pick-place c5-drop15 'keypoint_drop = 0.15'
run pick-place rgb '' rgb
run reach p2 'token_level = "p2"'
