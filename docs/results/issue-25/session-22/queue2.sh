#!/bin/bash
# After the wrist run: the same demo without the wrist pair, same commit, same development seeds.
while pgrep -f "demo --task hang --wrist" >/dev/null; do sleep 15; done
cd /work/main
LD_LIBRARY_PATH=/work/main/.mujoco/lib /var/tmp/exp/s22/bin/stereopolicy demo --task hang --eval-seed 5000 --out /var/tmp/exp/s22/demo-hang-dev > /var/tmp/exp/s22/demo-hang-dev.log 2>&1
echo "done2 $(date)" >> /var/tmp/exp/s22/queue.log
