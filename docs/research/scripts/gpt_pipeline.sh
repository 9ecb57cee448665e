#!/bin/bash
# MTD-GPT with an outcome head, from data recorded in-process (docs/research/outcome_head.md).
# usage: docs/research/scripts/gpt_pipeline.sh   (writes runs/data/ and runs/gpt_value/; every step resumes after a kill)
# The commands of today: the outcome head, counterfactual targets and `explore` are experiments of mtd_ros/research/;
# as they ran: `mtd train-gpt --value-head`, `gpt:checkpoint=...,margin=M`, `mtd dataset record --counterfactual`
# (docs/research/outcome_head.md and counterfactual.md, "Commands today").
set -euo pipefail
cd "$(dirname "$0")/../../.."  # the repository root
M=.venv/bin/mtd; D=runs/data
# 1. the experts driving, with a random step now and then (15 % of the steps), labelled by the experts
$M dataset record --policy random:seed=7 --teacher expert --beta 0.85 --episodes 300 --seed 30000 --chunk 50 -o $D/ds_explore
# 2. the experts driving, now and then holding another action for 1-4 steps, labelled by the experts
$M dataset record --policy explore:base=expert,epsilon=0.06,hold=4 --teacher expert --episodes "${HOLD_EPISODES:-600}" --seed 40000 --chunk 25 -o $D/ds_hold
# 3. (the experts' own drives through the stack: docs/data.md, dataset ds_expert)
# 4. one model: the action head clones the experts' labels, the outcome head learns each action's chance of arriving
$M research train-outcome-head --data $D/ds_hold $D/ds_explore $D/ds_expert --preset 1.2M -o runs/gpt_value --threads 1 --steps 3000 \
  --no-rtg-input --labels teacher-else-executed --eval-every 0 --snapshot-every 1000
# 5. choose the step and the margin on tuning seeds 500-549, then report on seeds 5000-5199 (docs/gpt.md)
# 6. DAgger with the experts labelling (docs/research/outcome_head.md, "DAgger"): the outcome-head GPT drives (round 1: the teacher's
#    action executed on 20 % of the steps), every visited state labelled by the experts; fine-tune on all the data
$M dataset record --policy "gpt_value:checkpoint=runs/gpt_value/gpt.json,margin=0.1" --teacher expert --beta 0.2 --episodes 300 --seed 50000 --chunk 25 -o $D/ds_dagger1
$M research train-outcome-head --data $D/ds_hold $D/ds_explore $D/ds_expert $D/ds_dagger1 --preset 1.2M -o runs/gpt_dagger1 --threads 1 --steps 1500 \
  --lr 3e-4 --min-lr 3e-5 --warmup-steps 50 --no-rtg-input --labels teacher-else-executed --margin 0.1 --eval-every 0 \
  --snapshot-every 500 --init runs/gpt_value/gpt.json
# 7. round 2: the round-1 model drives alone
$M dataset record --policy "gpt_value:checkpoint=runs/gpt_dagger1/gpt.json,margin=0.1" --teacher expert --episodes 300 --seed 50300 --chunk 25 --workers 1 -o $D/ds_dagger2
# 8. K = 1 without the previous action on all of it (docs/research/outcome_head.md, "Memoryless clones"; the experts'-data one: docs/research/scripts/study.sh)
$M research train-outcome-head --data $D/ds_hold $D/ds_explore $D/ds_expert $D/ds_dagger1 $D/ds_dagger2 --preset 1.2M -o runs/gpt_k1_all --threads 1 \
  --steps 4000 --eval-every 0 --context 1 --no-action-input --no-rtg-input --labels teacher-else-executed
# 9. counterfactual outcomes (docs/research/counterfactual.md): the round-1 model drives, the experts label each
#    state, and each of the three actions is taken on a copy of the env with the experts driving on from there
$M research record --policy "gpt_value:checkpoint=runs/gpt_dagger1/gpt.json,margin=0.1" --teacher expert --counterfactual expert \
  --episodes "${CF_EPISODES:-20}" --seed 50600 --chunk 5 -o $D/ds_cf1
# 10. fine-tune: the action head on all the experts' labels, the outcome head on the counterfactual outcomes only
#     (gpt_cf1) or on them and the episodes' outcomes elsewhere (gpt_cf1_both); an eighth of each batch from ds_cf1
for targets in counterfactual both; do
  $M research train-counterfactual --data $D/ds_hold $D/ds_explore $D/ds_expert $D/ds_dagger1 $D/ds_dagger2 $D/ds_cf1 --preset 1.2M \
    -o runs/gpt_cf1$([ $targets = both ] && echo _both) --threads 1 --steps 1000 --lr 3e-4 --min-lr 3e-5 --warmup-steps 50 \
    --no-rtg-input --labels teacher-else-executed --value-targets $targets --counterfactual-share 0.125 \
    --margin 0 --eval-every 0 --snapshot-every 500 --init runs/gpt_dagger1/gpt.json
done
