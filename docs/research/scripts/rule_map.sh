#!/bin/bash
# The rule with the map (docs/research/rule_map.md): the tuning of its prediction on the tuning seeds
# 500-549 (left and straight, 50 each; right checked for the chosen one), then the chosen one, `rule_map`, on the
# reported seeds 5000-5199 (spelt out as the rule with those parameters: rule_map is exactly that). Each step is skipped once its result file exists.
# usage: docs/research/scripts/rule_map.sh
set -euo pipefail
cd "$(dirname "$0")/../../.."  # the repository root
M=.venv/bin/mtd; T=docs/results/rule/tuning
mkdir -p $T
tune() {  # tune NAME SPEC [TASKS...]
  [ -f $T/$1.json ] || $M evaluate --policy "$2" --tasks "${@:3}" --episodes 50 --seed 500 --workers 2 --quiet --json $T/$1.json
}
tune line rule left straight right
tune map_all "rule:predict=map" left straight
tune map_steady "rule:predict=map,accel=0" left straight
tune map_steady_pet04 "rule:predict=map,accel=0,pet=0.4" left straight
tune map_steady_h5 "rule:predict=map,accel=0,horizon=5" left straight
tune map_steady_pet04_h5 "rule:predict=map,accel=0,pet=0.4,horizon=5" left straight
tune map_steady_pet04_h4 "rule:predict=map,accel=0,pet=0.4,horizon=4" left straight
tune map_steady_pet04_h3 "rule:predict=map,accel=0,pet=0.4,horizon=3" left straight
tune map_slow4_pet04_h4 "rule:predict=map,accel=2,accel_below=4,pet=0.4,horizon=4" left straight
tune rule_map rule_map left straight right
[ -f docs/results/rule/rule_map_seeds5000.json ] || $M evaluate --policy "rule:predict=map,accel=2,accel_below=2,pet=0.4,horizon=4" --episodes 200 --seed 5000 --workers 2 \
  --quiet --json docs/results/rule/rule_map_seeds5000.json
# Merges and wider leads (docs/research/rule_map.md, "Merges"): more tuning seeds, 600-899 for right (300), 600-799 for left and
# straight (200 each); then the chosen one on tuning seeds 500-549 and on the reported seeds 5000-5199.
sweep() {  # sweep NAME SPEC TASKS N
  [ -f $T/merge/$1.json ] || $M evaluate --policy "$2" --tasks $3 --episodes $4 --seed 600 --workers 2 --quiet \
    --json $T/merge/$1.json
}
mkdir -p $T/merge
sweep right_rule_map rule_map right 400  # seeds 600-999; the table compares its first 300
for p in merge_pet=1,lead_angle=60 accel_below=4; do
  sweep "right_${p//[=,]/_}" "rule_map:$p" right 300
done
for p in commit_horizon=6 commit_pet=1; do  # the check at the commitment (as it ran: rule_map:$p)
  sweep "right_${p//[=,]/_}" "rule_map_commit:$p" right 300
done
sweep left_straight_rule_map rule_map "left straight" 200
sweep left_straight_merge_pet_1_lead_angle_60 rule_map:merge_pet=1,lead_angle=60 "left straight" 200
[ -f $T/rule_map_merge.json ] || $M evaluate --policy rule_map:merge_pet=1,lead_angle=60 --episodes 50 --seed 500 \
  --workers 2 --quiet --json $T/rule_map_merge.json
[ -f docs/results/rule/rule_map_merge_seeds5000.json ] || $M evaluate --policy rule_map:merge_pet=1,lead_angle=60 \
  --episodes 200 --seed 5000 --workers 2 --quiet --json docs/results/rule/rule_map_merge_seeds5000.json
# Cars that wait for the ego (docs/research/rule_map.md, "Cars that wait for the ego"): waiting_gap on the same tuning seeds; then
# the chosen rule on tuning seeds 500-549 and on the reported seeds 5000-5199.
WAIT=rule_map:merge_pet=1,lead_angle=60,waiting_gap=25
sweep right_merge_waiting_gap_25 $WAIT right 300
sweep left_straight_merge_waiting_gap_25 $WAIT "left straight" 200
[ -f $T/rule_map_wait.json ] || $M evaluate --policy $WAIT --episodes 50 --seed 500 --workers 2 --quiet \
  --json $T/rule_map_wait.json
[ -f docs/results/rule/rule_map_wait_seeds5000.json ] || $M evaluate --policy $WAIT --episodes 200 --seed 5000 \
  --workers 2 --quiet --json docs/results/rule/rule_map_wait_seeds5000.json
