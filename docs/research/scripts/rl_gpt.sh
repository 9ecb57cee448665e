#!/bin/bash
# [rl] the paper's claim on the twin-trained experts: MTD-GPT (1.2M, observation only, as in the paper) trained
# on the shipped experts' drives, then scored on highway-env beside them (docs/rl.md, "MTD-GPT from their drives").
# Each stage skips what is done; a killed training resumes from its checkpoint.
#   record            the shipped experts' drives on the twin, EPISODES=1000 per task, seeds 60000+ (no tuning or
#                     reported seed); train with the same EPISODES to use them
#   train RUN [TASK]  RUN=multi: one GPT for the three tasks; RUN=TASK with TASK: one GPT for that task alone
#                     (STEPS=2000, EVERY=500 steps between snapshots by default; RANKS=2: under torchrun, DDP)
#   select RUN [TASK] every snapshot (SEL=N: every Nth step's) on highway-env tuning seeds 41000-41049
#                     (50 per task): the best mean success
#   score RUN STEP [TASK] the chosen snapshot on the reported seeds 5000-5199 (200 per task)
# usage: docs/research/scripts/rl_gpt.sh record   (writes runs/rl_gpt/, docs/results/rl/)
set -euo pipefail
cd "$(dirname "$0")/../../.."  # the repository root
M=.venv/bin/mtd; R=runs/rl_gpt; O=docs/results/rl; EPISODES=${EPISODES:-1000}
D=$R/ds_expert$([ $EPISODES = 1000 ] || echo _$EPISODES)  # the drives a run trains on
mkdir -p $R/select $O
policy() { echo "gpt:checkpoint=$R/$1/steps/$2/gpt.json"; }
case $1 in
  record)
    [ -f $D/manifest.json ] || $M dataset record --backend twin --policy expert --episodes $EPISODES --seed 60000 \
      --chunk 250 --batch 250 --workers ${WORKERS:-1} --quiet -o $D ;;
  train)
    tasks=(); [ -n "${3:-}" ] && tasks=(--tasks $3)
    resume=(); [ -e $R/$2/last ] && resume=(--resume)
    run=($M); [ "${RANKS:-1}" -gt 1 ] && run=(env GLOO_SOCKET_IFNAME=lo .venv/bin/torchrun --nproc-per-node $RANKS -m mtd_ros.cli)
    "${run[@]}" train-gpt --data $D --preset 1.2M --labels executed --steps ${STEPS:-2000} --snapshot-every ${EVERY:-500} \
      --eval-every 0 --threads 1 --seed 0 "${tasks[@]}" "${resume[@]}" --quiet -o $R/$2 ;;
  select)
    tasks=${3:-left straight right}
    for f in $R/$2/steps/*/gpt.json; do
      n=$(basename $(dirname $f))
      [ $((n % ${SEL:-1})) = 0 ] || continue  # SEL=2000: every 2000th step's snapshot only
      [ -f $R/select/$2_$n.json ] || $M evaluate --policy "$(policy $2 $n)" --tasks $tasks --episodes 50 \
        --seed 41000 --workers ${WORKERS:-1} --quiet --json $R/select/$2_$n.json
    done
    .venv/bin/python docs/research/scripts/rl_select.py ${3:-mean} $R/select/$2_*.json --json $O/select_gpt_$2.json ;;
  score)
    [ -f $O/table_gpt_$2_seeds5000.json ] || $M evaluate --policy "$(policy $2 $3)" --tasks ${4:-left straight right} \
      --episodes 200 --seed 5000 \
      --workers ${WORKERS:-1} --quiet --json $O/table_gpt_$2_seeds5000.json ;;
  *) echo "usage: $0 record|train|select|score RUN [STEP|TASK]" >&2; exit 2 ;;
esac
