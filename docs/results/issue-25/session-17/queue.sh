#!/usr/bin/env bash
# Issue 25: the hang learning curve at 4000 steps (both methods, the demo's recipe, 9 cm rig),
# closed-loop every 1000 steps on 20 development episodes (offset 5000; not the report seeds).
set -euo pipefail
cd /var/tmp/exp/s17/curve
while pgrep -f "stereopolicy demo --task insert" >/dev/null; do sleep 10; done
B=/var/tmp/exp/s17/stereopolicy
$B collect --task hang --episodes 1000 --out hang-data > collect.log 2>&1
for m in stereo rgb; do
  $B train --config $m.toml --dataset hang-data --steps 4000 --eval-every 1000 --eval-episodes 20 --eval-seed 5000 --out hang-$m-4000 > train-$m.log 2>&1
done
echo done > queue.done
