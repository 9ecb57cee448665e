#!/bin/bash
# MTD-GPT with a learned shield (docs/research/shield.md): the experts drive, now and then holding another
# action, with the clairvoyant shield vetoing any action that keeps no way out; every state is labelled with the
# experts' action and with its go / stop outcomes on copies of the simulator. One GPT learns the experts' actions
# and the chances of those outcomes, and drives by them (gpt:decode=shield). Then DAgger rounds: the shielded GPT
# drives, every state it visits is labelled the same way, and it is fine-tuned on everything so far.
# Every step resumes after a kill (a finished step is skipped).
# usage: docs/research/scripts/gpt_shield.sh [ROUNDS]   (ROUNDS default 1; EPISODES=120 per task for round 0, DAGGER=60 per round;
#        THRESHOLD=0.9 for the DAgger drivers; writes runs/data, runs/shield, docs/results/gpt/tuning/shield_*.json)
set -euo pipefail
cd "$(dirname "$0")/../../.."  # the repository root
M=.venv/bin/mtd; D=runs/data; O=runs/shield; ROUNDS=${1:-1}
EPISODES=${EPISODES:-120}; DAGGER=${DAGGER:-60}; THRESHOLD=${THRESHOLD:-0.9}
mkdir -p $O docs/results/gpt/tuning
# The commands of today (mtd_ros/research/shield.py); as it ran: `mtd train-gpt --shield-head`, `mtd dataset record
# --shield`, `gpt:checkpoint=...,threshold=T` (docs/research/shield.md, "Commands today").
train() {  # train OUT FLAGS...: resumable
  [ -f $1/gpt.json ] || $M research train-shield -o "$1" --preset 1.2M --threads 1 --eval-every 0 --quiet \
    $([ -d $1/last ] && echo --resume) "${@:2}"
}
tune() {  # tune NAME CHECKPOINT: success on the tuning seeds 500-549, 50 per task, at three thresholds
  for t in 0.8 0.9 0.95; do
    [ -f docs/results/gpt/tuning/shield_$1_t$t.json ] || $M evaluate --policy "gpt_shield:checkpoint=$2,threshold=$t" \
      --episodes 50 --seed 500 --workers 2 --quiet --json docs/results/gpt/tuning/shield_$1_t$t.json
  done
}
# 1. the experts' drives (docs/data.md's `expert`, seeds 10000-10257: action labels only)
[ -f $D/ds_expert/manifest.json ] || $M dataset record --policy expert --episodes 258 --seed 10000 --chunk 43 -o $D/ds_expert
# 2. shield data: the experts drive with held deviations, the clairvoyant shield vetoes, every state labelled
[ -f $D/ds_shield0/manifest.json ] || $M research record --policy explore:base=expert,epsilon=0.06,hold=4 \
  --teacher expert --shield --shielded --episodes "$EPISODES" --seed 60000 --chunk 10 -o $D/ds_shield0
DATA="$D/ds_expert $D/ds_shield0"
# 3. one GPT: the experts' actions (their labels where there) and the shield's chances, 2,000 steps
# shellcheck disable=SC2086
train $O/s0 --data $DATA --steps 2000 --labels teacher-else-executed --threshold "$THRESHOLD"
tune s0 $O/s0/gpt.json
# 4. DAgger: round r's shielded model drives (seeds 60000 + 1000 r), every visited state labelled; fine-tune
for r in $(seq 1 "$ROUNDS"); do
  prev=$O/s$((r - 1))
  [ -f $D/ds_shield_r$r/manifest.json ] || $M research record --policy "gpt_shield:checkpoint=$prev/gpt.json,threshold=$THRESHOLD" \
    --teacher expert --shield --episodes "$DAGGER" --seed $((60000 + 1000 * r)) --chunk 10 -o $D/ds_shield_r$r
  DATA="$DATA $D/ds_shield_r$r"
  # shellcheck disable=SC2086
  train $O/s$r --data $DATA --steps 1000 --lr 3e-4 --min-lr 3e-5 --warmup-steps 50 \
    --labels teacher-else-executed --threshold "$THRESHOLD" --init $prev/gpt.json
  tune s$r $O/s$r/gpt.json
done
