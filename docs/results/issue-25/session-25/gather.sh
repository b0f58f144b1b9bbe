#!/bin/bash
# Copies what the session-25 hang seeds produced into the docs folder and compares them.
set -e
export LD_LIBRARY_PATH=/work/main/.mujoco/lib
O=/work/main/docs/results/issue-25/session-25
cp /var/tmp/exp/s25/queue.sh $O/
for s in 2 3 4; do for m in stereo rgb; do
  D=/var/tmp/exp/s25/hang-seed$s/$m; T=$O/seed$s/$m; mkdir -p $T
  cp $D/recipe.toml $D/loss.png $D/eval-report/results.json $D/eval-report/rollouts.png $T/
  python3 - "$D/../$m-train.log" > $T/train.json <<'PY'
import sys, re
t = open(sys.argv[1]).read()
print(t[t.index('{'):t.index('}') + 1])
PY
done; done
cd /work/main
/var/tmp/exp/s25/bin/stereopolicy compare \
  stereo=docs/results/demo-hang/stereo/eval stereo=docs/results/issue-25/session-23/stereo/results.json \
  stereo=$O/seed2/stereo/results.json stereo=$O/seed3/stereo/results.json stereo=$O/seed4/stereo/results.json \
  rgb=docs/results/demo-hang/rgb/eval rgb=docs/results/issue-25/session-23/rgb/results.json \
  rgb=$O/seed2/rgb/results.json rgb=$O/seed3/rgb/results.json rgb=$O/seed4/rgb/results.json \
  --title "hang, 5 training seeds each" --out $O/compare
