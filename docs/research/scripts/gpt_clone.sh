#!/bin/bash
# MTD-GPT as a closer clone of its experts (docs/research/closer_clone.md): the paper's recipe (return-to-go input,
# one head) on 3x the experts' drives; then DAgger rounds in which the GPT drives and the experts label every state
# it visits; distillation of the experts' action probabilities; and the arrived episodes only. Every step resumes
# after a kill (a finished step is skipped).
# usage: docs/research/scripts/gpt_clone.sh [ROUNDS]   (ROUNDS default 1; EPISODES=200 per task and round; writes runs/data, runs/clone)
set -euo pipefail
cd "$(dirname "$0")/../../.."  # the repository root
M=.venv/bin/mtd; D=runs/data; O=runs/clone; ROUNDS=${1:-1}; EPISODES=${EPISODES:-200}
mkdir -p $O docs/results/gpt/tuning
train() {  # train OUT FLAGS...: resumable ($TRAIN: the command, train-gpt unless set)
  # shellcheck disable=SC2086
  [ -f $1/gpt.json ] || $M ${TRAIN:-train-gpt} -o "$1" --preset 1.2M --threads 1 --eval-every 0 --quiet \
    $([ -d $1/last ] && echo --resume) "${@:2}"
}
tune() {  # tune NAME CHECKPOINT: success on the tuning seeds 500-549, 50 per task
  [ -f docs/results/gpt/tuning/clone_$1.json ] || $M evaluate --policy "gpt:checkpoint=$2" --episodes 50 --seed 500 \
    --workers 1 --quiet --json docs/results/gpt/tuning/clone_$1.json
}
# 1. the experts' drives: the 774 of docs/data.md's `expert` (seeds 10000-10257) and 1,548 more (seeds 10258-10773)
[ -f $D/ds_expert/manifest.json ] || $M dataset record --policy expert --episodes 258 --seed 10000 --chunk 43 -o $D/ds_expert
[ -f $D/ds_expert_more/manifest.json ] || $M dataset record --policy expert --episodes 516 --seed 10258 --chunk 43 -o $D/ds_expert_more
DATA="$D/ds_expert $D/ds_expert_more"
# 2. the shipped model's recipe on the 3x data, 3,000 steps
train $O/r0 --data $DATA --steps 3000
tune r0 $O/r0/gpt.json
# 3. DAgger: round r's model drives (seeds 51000 + 1000 r), the experts label; fine-tune on everything so far
for r in $(seq 1 "$ROUNDS"); do
  prev=$O/r$((r - 1))
  [ -f $D/ds_clone_r$r/manifest.json ] || $M dataset record --policy "gpt:checkpoint=$prev/gpt.json" --teacher expert \
    --episodes "$EPISODES" --seed $((51000 + 1000 * r)) --chunk 50 --workers 1 -o $D/ds_clone_r$r
  DATA="$DATA $D/ds_clone_r$r"
  # shellcheck disable=SC2086
  train $O/r$r --data $DATA --steps 1000 --lr 3e-4 --min-lr 3e-5 --warmup-steps 50 --labels teacher-else-executed \
    --init $prev/gpt.json
  tune r$r $O/r$r/gpt.json
done
# 4. distillation: the same data relabelled with the experts' action probabilities, learned instead of the labels
for d in ds_expert ds_expert_more; do
  [ -f $D/${d}_soft/manifest.json ] || $M dataset relabel $D/$d --teacher expert -o $D/${d}_soft
done
# as it ran: train-gpt ... --labels teacher --soft-labels; today the experiment's trainer (mtd_ros/research/soft_labels.py)
TRAIN="research train-soft-labels" train $O/soft_r0 --data $D/ds_expert_soft $D/ds_expert_more_soft --steps 3000 --labels teacher
tune soft_r0 $O/soft_r0/gpt.json
# 5. the 3x model fine-tuned on the arrived episodes only (filtered cloning)
train $O/r0_success --data $D/ds_expert $D/ds_expert_more --steps 1000 --lr 3e-4 --min-lr 3e-5 --warmup-steps 50 \
  --success-only --init $O/r0/gpt.json
tune r0_success $O/r0_success/gpt.json
