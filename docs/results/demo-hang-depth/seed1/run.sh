#!/bin/bash
# hang-depth, training seed 1 of both demo recipes on the demo's dataset, report seeds.
set -e
export LD_LIBRARY_PATH=/work/main/.mujoco/lib
B=/var/tmp/stereopolicy-ci-target/release/stereopolicy
R=/var/tmp/exp/s25/demo-hang-depth
D=/var/tmp/exp/s25/hang-depth-seed1
mkdir -p $D
for m in stereo rgb; do
  $B train --config $R/$m/recipe.toml --seed 1 --out $D/$m > $D/$m-train.log 2>&1
  $B eval --checkpoint $D/$m/checkpoint --episodes 50 --seed 500000 --out $D/$m/eval-report > $D/$m-eval.log 2>&1
  echo "$m done $(date)" >> $D/queue.out
done
