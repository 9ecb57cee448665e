#!/bin/bash
# MTD-GPT taught by the rule with the map (docs/research/rule_map_clone.md): the GPT
# clones rule_map's drives, then DAgger rounds in which the GPT drives and rule_map labels every state it visits. Its
# labels depend only on the observation, so, unlike the experts off their own states or the clairvoyant oracle, it is
# a teacher for any state a student reaches. Every step resumes after a kill (a finished step is skipped).
# usage: docs/research/scripts/gpt_rule_map.sh [ROUNDS]   (ROUNDS default 1; EPISODES=300 per task of rule_map's drives, seeds 70000+;
#        DAGGER=200 per task and round, seeds 71000 + 1000 r; writes runs/data, runs/rule_map)
set -euo pipefail
cd "$(dirname "$0")/../../.."  # the repository root
M=.venv/bin/mtd; D=runs/data; O=runs/rule_map; ROUNDS=${1:-1}; EPISODES=${EPISODES:-300}; DAGGER=${DAGGER:-200}
mkdir -p $O docs/results/gpt/tuning
train() {  # train OUT FLAGS...: resumable
  [ -f $1/gpt.json ] || $M train-gpt -o "$1" --preset 1.2M --threads 1 --eval-every 0 --quiet \
    $([ -d $1/last ] && echo --resume) "${@:2}"
}
tune() {  # tune NAME CHECKPOINT: success on the tuning seeds 500-549, 50 per task
  [ -f docs/results/gpt/tuning/rule_map_$1.json ] || $M evaluate --policy "gpt:checkpoint=$2" --episodes 50 --seed 500 \
    --workers 2 --quiet --json docs/results/gpt/tuning/rule_map_$1.json
}
# 1. rule_map's own drives
[ -f $D/ds_rule_map/manifest.json ] || $M dataset record --policy rule_map --episodes "$EPISODES" --seed 70000 --chunk 50 \
  -o $D/ds_rule_map
DATA="$D/ds_rule_map"
# 2. the shipped model's recipe on them, 3,000 steps
train $O/r0 --data $DATA --steps 3000
tune r0 $O/r0/gpt.json
# 3. DAgger: round r's model drives, rule_map labels every state; fine-tune on everything so far
for r in $(seq 1 "$ROUNDS"); do
  prev=$O/r$((r - 1))
  [ -f $D/ds_rule_map_r$r/manifest.json ] || $M dataset record --policy "gpt:checkpoint=$prev/gpt.json" \
    --teacher rule_map --episodes "$DAGGER" --seed $((71000 + 1000 * r)) --chunk 50 -o $D/ds_rule_map_r$r
  DATA="$DATA $D/ds_rule_map_r$r"
  # shellcheck disable=SC2086
  train $O/r$r --data $DATA --steps 1000 --lr 3e-4 --min-lr 3e-5 --warmup-steps 50 --labels teacher-else-executed \
    --init $prev/gpt.json
  tune r$r $O/r$r/gpt.json
done
