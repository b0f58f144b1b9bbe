#!/bin/bash
# Session 25: training seeds 2, 3 and 4 of both hang demo recipes, evaluated on the report seeds.
# Rerun to resume: a finished step is skipped, an interrupted train resumes from its checkpoint.
set -e
export LD_LIBRARY_PATH=/work/main/.mujoco/lib
B=/var/tmp/exp/s25/bin/stereopolicy
R=/work/main/docs/results/issue-25/session-23
DATA=/var/tmp/exp/s22/demo-hang-dev/data
Q=/var/tmp/exp/s25/queue.out
if [ ! -e $DATA/.collected ]; then
  rm -rf $DATA
  $B collect --task hang --episodes 1000 --seed 0 --workers 2 --out $DATA > /var/tmp/exp/s25/collect.log 2>&1
  touch $DATA/.collected
  echo "collect done $(date)" >> $Q
fi
for s in ${SEEDS:-2 3 4}; do
  for m in stereo rgb; do
    D=/var/tmp/exp/s25/hang-seed$s
    mkdir -p $D
    if [ ! -e $D/$m/eval-report/results.json ]; then
      if [ -e $D/$m/checkpoint ]; then
        $B train --resume --out $D/$m > $D/$m-train.log 2>&1
      else
        $B train --config $R/$m/recipe.toml --seed $s --out $D/$m > $D/$m-train.log 2>&1
      fi
      echo "seed $s $m trained $(date)" >> $Q
      $B eval --checkpoint $D/$m/checkpoint --episodes 50 --seed 500000 --out $D/$m/eval-report > $D/$m-eval.log 2>&1
      echo "seed $s $m evaluated $(date)" >> $Q
    fi
  done
done
