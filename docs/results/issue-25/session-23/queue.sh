#!/bin/bash
set -e
export LD_LIBRARY_PATH=/work/main/.mujoco/lib
B=/var/tmp/exp/s23/bin3/stereopolicy
D=/var/tmp/exp/s23/hang-seed1
for m in stereo rgb; do
  $B train --config /var/tmp/exp/s22/demo-hang-dev/$m/recipe.toml --seed 1 --out $D/$m > $D/$m-train.log 2>&1
  $B eval --checkpoint $D/$m/checkpoint --episodes 50 --seed 500000 --out $D/$m/eval-report > $D/$m-eval.log 2>&1
  echo "$m done $(date)" >> $D/queue.out
done
