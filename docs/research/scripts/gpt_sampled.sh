#!/bin/bash
# A GPT taught by `sampled` (docs/research/sampled.md, "p3"): the shipped p2, fine-tuned on
# drives recorded by `sampled:frequency=5` (the shipped teacher checked on sampled futures, docs/scenario.md), whose
# executed actions are the labels. The recording is resumable (a killed run continues from its finished chunks of 5
# episodes per task, about 20 s an episode per core); N episodes per task are joined from the first N / 5 chunks.
# usage: N=120 docs/research/scripts/gpt_sampled.sh   (seeds 77500+; writes runs/data/ds_sampled_f5, runs/assess/p3*)
set -euo pipefail
cd "$(dirname "$0")/../../.."  # the repository root
M=.venv/bin/mtd; D=runs/data; O=runs/assess; N=${N:-120}
RULE=rule_map:merge_pet=1,lead_angle=60,waiting_gap=25; INPUTS=observation+$RULE
mkdir -p docs/results/gpt/tuning
# 1. sampled's drives
$M dataset record --policy sampled:frequency=5 --episodes "$N" --seed 77500 --chunk 5 --workers 2 -o $D/ds_sampled_f5 \
  --quiet
# 2. p2 fine-tuned on them, one thread each: p3 for 500 steps at a tenth of p2's learning rate, p3_long for 1,500 at
# half of it
tune() {  # tune NAME STEPS LR MIN_LR
  [ -f $O/$1/gpt.json ] || $M train-gpt -o $O/$1 --init mtd_ros/gpt/shipped/gpt.json --preset 1.2M --threads 1 \
    --eval-every 0 --inputs $INPUTS --labels teacher-else-executed --lr "$3" --min-lr "$4" --steps "$2" --data $D/ds_sampled_f5 --snapshot-every 250 --quiet $([ -d $O/$1/last ] && echo --resume)
}
tune p3 500 6e-5 6e-6 &
tune p3_long 1500 3e-4 3e-5 &
wait
# 3. tuning seeds 500-549, 50 per task
for name in p3 p3_long; do
  [ -f docs/results/gpt/tuning/assess_$name.json ] || $M evaluate --policy "gpt:checkpoint=$O/$name/gpt.json" \
    --episodes 50 --seed 500 --workers 2 --quiet --json docs/results/gpt/tuning/assess_$name.json
done
# 4. how repeatable sampled's decisions are, on its first 4 chunks (20 drives per task): labelled again by its rule,
# and by another draw of its futures (each episode replayed, two chunks at a time); `deviations` then counts where
# each label leaves the executed action (the first draw's)
C=$D/ds_sampled_f5/chunks
[ -f $D/ds_sampled_f5_rule/manifest.json ] || $M dataset relabel --teacher $RULE $D/ds_sampled_f5 -o $D/ds_sampled_f5_rule
$M dataset deviations $D/ds_sampled_f5_rule  # where sampled left its rule, over all its drives
for k in 00000 00001 00002 00003; do
  [ -f $D/sampled_f5_rule/$k/manifest.json ] || $M dataset relabel --teacher $RULE $C/$k -o $D/sampled_f5_rule/$k
done
for pair in "00000 00001" "00002 00003"; do
  for k in $pair; do
    [ -f $D/sampled_f5_draw1/$k/manifest.json ] || $M dataset relabel --teacher sampled_switches:frequency=5,draw=1 $C/$k \
      -o $D/sampled_f5_draw1/$k &
  done
  wait
done
$M dataset deviations $D/sampled_f5_rule/0000[0-3]  # its last table: the 4 chunks together
$M dataset deviations $D/sampled_f5_draw1/0000[0-3]
