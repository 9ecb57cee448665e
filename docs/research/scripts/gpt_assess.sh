#!/bin/bash
# The shipped MTD-GPT (docs/research/assessment.md): `--inputs observation+rule_map` gives
# the model, beside the normalised observation, the quantities rule_map decides from (room to the stop line, each
# speed profile's time to the nearest car predicted along its lane, the lead car). Data: rule_map's drives and the
# DAgger round of docs/research/scripts/gpt_rule_map.sh (run that first: `docs/research/scripts/gpt_rule_map.sh 1`), labelled by rule_map. Also
# records rule_map with held deviations (labelled by rule_map) and trains an outcome head on it (tried, not
# shipped). Every step resumes after a kill (a finished step is skipped).
# Then (6-7) the same drives relabelled by rule_map with merges and wider leads ($RULE, docs/research/rule_map.md "Merges") and
# the same recipe on them, assessed by that rule: p1. Then (8-9) the same again with $RULE2, which also knows the cars
# that wait for the standing ego (waiting_gap, docs/research/rule_map.md "Cars that wait for the ego"): p2.
# usage: docs/research/scripts/gpt_assess.sh   (HOLD=300 per task, seeds 73000+; writes runs/data, runs/assess)
set -euo pipefail
cd "$(dirname "$0")/../../.."  # the repository root
M=.venv/bin/mtd; D=runs/data; O=runs/assess; HOLD=${HOLD:-300}; RULE=rule_map:merge_pet=1,lead_angle=60
RULE2=$RULE,waiting_gap=25
mkdir -p $O docs/results/gpt/tuning
for d in ds_rule_map ds_rule_map_r1; do
  [ -f $D/$d/manifest.json ] || { echo "$D/$d is missing: run docs/research/scripts/gpt_rule_map.sh 1 first" >&2; exit 1; }
done
assess() {  # assess NAME INPUTS DATA...: p0's recipe, 1,500 steps on one thread, resumable
  [ -f $O/$1/gpt.json ] || $M train-gpt -o $O/$1 --preset 1.2M --threads 1 --eval-every 0 --inputs "$2" \
    --labels teacher-else-executed --data "${@:3}" --steps 1500 --snapshot-every 500 $([ -d $O/$1/last ] && echo --resume)
}
report() {  # report NAME TABLE: tuning seeds 500-549, 50 per task; then the reported seeds 5000-5199, 200 (run once)
  [ -f docs/results/gpt/tuning/assess_$1.json ] || $M evaluate --policy "gpt:checkpoint=$O/$1/gpt.json" --episodes 50 \
    --seed 500 --workers 2 --quiet --json docs/results/gpt/tuning/assess_$1.json
  [ -f docs/results/gpt/$2 ] || $M evaluate --policy "gpt:checkpoint=$O/$1/gpt.json" --episodes 200 --seed 5000 \
    --workers 2 --quiet --json docs/results/gpt/$2
}
relabelled() {  # relabelled NAME SUFFIX RULE: RULE labels rule_map's drives again (ds_*_SUFFIX), then assess and report
  for d in ds_rule_map ds_rule_map_r1; do
    [ -f $D/${d}_$2/manifest.json ] || $M dataset relabel --teacher $3 $D/$d -o $D/${d}_$2 &
  done
  wait
  assess $1 "observation+$3" $D/ds_rule_map_$2 $D/ds_rule_map_r1_$2
  report $1 table_assess_$1_seeds5000.json
}
# 1-2. the GPT on rule_map's labels (p0, shipped before p1)
assess p0 observation+rule_map $D/ds_rule_map $D/ds_rule_map_r1
report p0 table_assess_seeds5000.json
# 3. ship it: .venv/bin/python -m mtd_ros.gpt.ship --source runs/assess/p0 --evaluation docs/results/gpt/tuning/assess_p0.json
# 4. for the next step: rule_map with held deviations, labelled by rule_map
[ -f $D/ds_rule_map_hold/manifest.json ] || $M dataset record --policy explore:base=rule_map,epsilon=0.06,hold=4 \
  --teacher rule_map --episodes "$HOLD" --seed 73000 --chunk 50 --workers 1 -o $D/ds_rule_map_hold
# 5. the outcome head on the same inputs (tried, not shipped: docs/research/assessment.md)
# as it ran: mtd train-gpt ... --value-head --no-rtg-input, gpt:checkpoint=...,margin=M (mtd_ros/research/outcome_head.py)
[ -f $O/v0/gpt.json ] || $M research train-outcome-head -o $O/v0 --preset 1.2M --threads 1 --eval-every 0 --inputs observation+rule_map \
  --labels teacher-else-executed --no-rtg-input --data $D/ds_rule_map $D/ds_rule_map_r1 \
  $D/ds_rule_map_hold --steps 1500 --quiet $([ -d $O/v0/last ] && echo --resume)
[ -f docs/results/gpt/tuning/assess_v0.json ] || $M evaluate --policy "gpt_value:checkpoint=$O/v0/gpt.json,margin=0" \
  "gpt_value:checkpoint=$O/v0/gpt.json,margin=0.1" --episodes 50 --seed 500 --workers 2 --quiet \
  --json docs/results/gpt/tuning/assess_v0.json
# 6-7. $RULE relabels the same drives (one decision per step, no simulator); p1 is p0's recipe on them, assessed by it;
# tuning and reported seeds; ship: .venv/bin/python -m mtd_ros.gpt.ship --source runs/assess/p1 --evaluation docs/results/gpt/tuning/assess_p1.json
relabelled p1 merge $RULE
# 8-9. the same with $RULE2: p2 (ship as p1)
relabelled p2 wait $RULE2
