#!/bin/bash
# [rl] PPO-Attention on the twin, scored on highway-env (docs/experts.md, "Experts trained on the twin").
# Each stage skips what is done and resumes a killed training from its checkpoint.
#   train TASK warm|scratch   3M env steps on the twin (256 rows, one thread), a snapshot every 49,152 steps
#                              (STEPS=1000000 for a shorter run; running again with a larger STEPS goes on from it)
#   select TASK RUN            every 4th snapshot and the last screened on the twin (seeds 41000-41499, 500 each),
#                              then the twin's best 3 on highway-env, tuning seeds 41000-41099 (100 each): the best
#                              of those is chosen
#   curve TASK RUN             the scaling points (about 1e5, 1e6 and 3e6 steps) on seeds 43000-43099 (100 each)
#   score TASK RUN STEP        the chosen snapshot on the reported seeds 5000-5199 (200), beside the shipped policies
# usage: docs/research/scripts/rl_twin.sh train left warm   (writes runs/rl/, docs/results/rl/)
set -euo pipefail
cd "$(dirname "$0")/../../.."  # the repository root
M=.venv/bin/mtd; R=runs/rl; O=docs/results/rl
STEPS=${STEPS:-3000000}; EVERY=49152; HP="rollout=32 learning_rate=1e-4 ent_coef=0.005 threads=1"
mkdir -p $R/screen $R/select $O
snapshot() { echo "expert:$1=$R/$2/checkpoints/step_$3.json,tasks=$1"; }
case $1 in
  train)
    init=(); [ "$3" = warm ] && init=(--init docs/results/rl/warm_start/$2.json)  # the experts shipped before [rl]
    seed=1; [ "$3" = scratch ] && HP="$HP learning_rate=5e-4 ent_coef=0.01"
    $M train-expert --backend twin --task $2 --steps $STEPS --envs 256 --seed $seed "${init[@]}" \
      --checkpoint-every $EVERY --hp $HP --quiet -o $R/$2_$3 ;;
  select)
    last=$(ls $R/$2_$3/checkpoints/step_*.json | sed 's/.*step_//; s/.json//' | sort -n | tail -1)
    for f in $R/$2_$3/checkpoints/step_*.json; do
      n=$(basename $f .json); n=${n#step_}
      [ $((n % (4 * EVERY))) = 0 ] || [ $n = $last ] || continue
      [ -f $R/screen/$2_$3_$n.json ] || $M evaluate --backend twin --batch 250 --policy "$(snapshot $2 $2_$3 $n)" \
        --tasks $2 --episodes 500 --seed 41000 --quiet --json $R/screen/$2_$3_$n.json
    done
    .venv/bin/python docs/research/scripts/rl_select.py $2 $R/screen/$2_$3_*.json --json $O/screen_$2_$3.json >/dev/null
    for n in $(.venv/bin/python docs/research/scripts/rl_select.py $2 $R/screen/$2_$3_*.json --top 3); do
      [ -f $R/select/$2_$3_$n.json ] || $M evaluate --policy "$(snapshot $2 $2_$3 $n)" --tasks $2 --episodes 100 \
        --seed 41000 --workers ${WORKERS:-1} --quiet --json $R/select/$2_$3_$n.json
    done
    .venv/bin/python docs/research/scripts/rl_select.py $2 $R/select/$2_$3_*.json --json $O/select_$2_$3.json ;;
  curve)
    [ "$3" = warm ] && { [ -f $O/curve_$2_warm_0.json ] || $M evaluate --policy "expert:$2=$O/warm_start/$2.json,tasks=$2" \
      --tasks $2 --episodes 100 --seed 43000 --workers ${WORKERS:-1} --quiet --json $O/curve_$2_warm_0.json; }
    for n in 98304 983040 3006464; do
      [ -f $R/$2_$3/checkpoints/step_$n.json ] || continue
      [ -f $O/curve_$2_$3_$n.json ] || $M evaluate --policy "$(snapshot $2 $2_$3 $n)" --tasks $2 --episodes 100 \
        --seed 43000 --workers ${WORKERS:-1} --quiet --json $O/curve_$2_$3_$n.json
    done ;;
  score)
    [ -f $O/table_$2_$3_seeds5000.json ] || $M evaluate --policy "$(snapshot $2 $2_$3 $4)" --tasks $2 \
      --episodes 200 --seed 5000 --workers ${WORKERS:-1} --quiet --json $O/table_$2_$3_seeds5000.json ;;
  *) echo "usage: $0 train|select|curve|score TASK RUN [STEP]" >&2; exit 2 ;;
esac
