#!/bin/bash
# MTD-GPT that sees rule_map's assessment of each step (docs/gpt.md, "A GPT that sees the rule's assessment"):
# `--inputs observation+rule_map` gives the model, beside the normalised observation, the quantities rule_map
# decides from (room to the stop line, each speed profile's time to the nearest predicted conflict, the lead car).
# Data: rule_map's drives and docs/gpt_rule_map.sh's DAgger round (both recorded there), plus rule_map driving with
# held deviations (DART), labelled by rule_map. Then DAgger rounds: the GPT drives, rule_map labels.
# Every step resumes after a kill (a finished step is skipped).
# usage: docs/gpt_assess.sh [ROUNDS]   (ROUNDS default 1; HOLD=300 per task, seeds 73000+; DAGGER=200 per task and
#        round, seeds 74000 + 1000 r; STEPS=2000; writes runs/data, runs/assess)
set -euo pipefail
cd "$(dirname "$0")/.."  # the repository root
M=.venv/bin/mtd; D=runs/data; O=runs/assess; ROUNDS=${1:-1}; HOLD=${HOLD:-300}; DAGGER=${DAGGER:-200}
STEPS=${STEPS:-2000}
mkdir -p $O docs/results/gpt/tuning
train() {  # train OUT FLAGS...: resumable
  [ -f $1/gpt.json ] || $M train-gpt -o "$1" --preset 1.2M --threads 1 --eval-every 0 --quiet \
    --inputs observation+rule_map --labels teacher-else-executed $([ -d $1/last ] && echo --resume) "${@:2}"
}
tune() {  # tune NAME CHECKPOINT: success on the tuning seeds 500-549, 50 per task
  [ -f docs/results/gpt/tuning/assess_$1.json ] || $M evaluate --policy "gpt:checkpoint=$2" --episodes 50 --seed 500 \
    --workers 2 --quiet --json docs/results/gpt/tuning/assess_$1.json
}
for d in ds_rule_map ds_rule_map_r1; do
  [ -f $D/$d/manifest.json ] || { echo "$D/$d is missing: run docs/gpt_rule_map.sh 1 first" >&2; exit 1; }
done
# 1. rule_map with held deviations, labelled by rule_map
[ -f $D/ds_rule_map_hold/manifest.json ] || $M dataset record --policy explore:base=rule_map,epsilon=0.06,hold=4 \
  --teacher rule_map --episodes "$HOLD" --seed 73000 --chunk 50 -o $D/ds_rule_map_hold
DATA="$D/ds_rule_map $D/ds_rule_map_r1 $D/ds_rule_map_hold"
# 2. the GPT on all three
# shellcheck disable=SC2086
train $O/a0 --data $DATA --steps "$STEPS"
tune a0 $O/a0/gpt.json
# 3. DAgger: round r's model drives, rule_map labels every state; fine-tune on everything so far
for r in $(seq 1 "$ROUNDS"); do
  prev=$O/a$((r - 1))
  [ -f $D/ds_assess_r$r/manifest.json ] || $M dataset record --policy "gpt:checkpoint=$prev/gpt.json" \
    --teacher rule_map --episodes "$DAGGER" --seed $((74000 + 1000 * r)) --chunk 50 -o $D/ds_assess_r$r
  DATA="$DATA $D/ds_assess_r$r"
  # shellcheck disable=SC2086
  train $O/a$r --data $DATA --steps 1000 --lr 3e-4 --min-lr 3e-5 --warmup-steps 50 --init $prev/gpt.json
  tune a$r $O/a$r/gpt.json
done
