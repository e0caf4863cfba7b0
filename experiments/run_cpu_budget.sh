#!/bin/bash
# The experiment budget that fits this 2-core machine in one session (one core, sequential).
cd "$(dirname "$0")/.."
export MUJOCO_GL=egl HF_HUB_OFFLINE=1 OMP_NUM_THREADS=1
O=outputs/experiments
B="--seeds 2 --tasks push-v3 --offline_steps 300 --online_steps 500 --eval_episodes 10"
P=.venv/bin/python
$P experiments/main_comparison.py $B --pixel_tasks none --methods cqnas_k4 cqn act --act_set batch_size=64 --out $O/main_comparison
$P experiments/execution_modes.py $B --cqnas_k 4 --reuse_from $O/main_comparison --out $O/execution_modes
$P experiments/compute.py --results_from $O/main_comparison --act_set batch_size=64 --out $O/compute
$P experiments/backups.py $B --cqnas_k 4 --reuse_from $O/main_comparison --out $O/backups
# the noise sweep ran with one seed (what was left of the session): B with --seeds 1
$P experiments/noise_sweep.py ${B/--seeds 2/--seeds 1} --cqnas_k 4 --reuse_from $O/main_comparison --out $O/noise_sweep
