#!/bin/bash
# After the ALOHA demo: hang with the wrist stereo pair (the paper's default camera set), both methods, on the development seeds (offset 5000).
while pgrep -f "demo --aloha insertion" >/dev/null; do sleep 20; done
cd /work/main
STEREOPOLICY_ALOHA_ASSETS=/work/main/.aloha/gym_aloha-0.1.5/assets LD_LIBRARY_PATH=/work/main/.mujoco/lib \
  /var/tmp/exp/s22/bin/stereopolicy demo --task hang --wrist --eval-seed 5000 --out /var/tmp/exp/s22/demo-hang-wrist-dev > /var/tmp/exp/s22/demo-hang-wrist-dev.log 2>&1
echo "done $(date)" >> /var/tmp/exp/s22/queue.log
