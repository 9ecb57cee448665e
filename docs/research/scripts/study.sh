#!/bin/bash
# The studies of docs/study.md, one `mtd evaluate --json` file per condition (a file that exists is kept: rerun
# after deleting it). Seeds 6000+ are the study's: no training or selection used them.
# usage: docs/research/scripts/study.sh [generalisation] [ablations] [per_task] [scaling] [step_cost]   (GPT=spec overrides the GPT row, WHO="baselines oracle gpt" the rows run; WORKERS=2)
set -euo pipefail
cd "$(dirname "$0")/../../.."  # the repository root
M=.venv/bin/mtd; R=docs/results/study; W=${WORKERS:-2}; GPT=${GPT:-gpt:checkpoint=paper}
mkdir -p $R
run() {  # run FILE ARGS...: `mtd evaluate ARGS --json FILE` unless FILE exists
  local out=$1; shift
  [ -f "$out" ] || $M evaluate "$@" --workers "$W" --quiet --json "$out"
}
generalisation() {  # 100 episodes per task, seeds 6100-6199, five traffic conditions
  local -A scen=([default]="" [sparse]="spawn_probability=0.3" [dense]="spawn_probability=0.9"
                 [aggressive]="style_weights=1,0,0" [defensive]="style_weights=0,0,1")
  for name in sparse default dense aggressive defensive; do
    for who in ${WHO:-baselines oracle gpt}; do
      case $who in baselines) p="expert rule";; oracle) p=oracle;; gpt) p=$GPT;; esac
      # shellcheck disable=SC2086
      run $R/generalisation_${name}_$who.json --policy $p --episodes 100 --seed 6100 ${scen[$name]:+--scenario ${scen[$name]}}
    done
  done
  for kind in density styles; do
    case $kind in density) names="sparse default dense";; styles) names="aggressive default defensive";; esac
    files=(); for name in $names; do files+=($R/generalisation_${name}_{baselines,oracle,gpt}.json); done
    # one x point per condition: the three files of a condition are merged by `mtd plot sweep --group 3`
    $M plot sweep "${files[@]}" --group 3 --labels $names -o docs/figures/study_generalisation_$kind.png
  done
}
train() {  # train NAME FLAGS...: one ablation model on the experts' drives, the shipped model's recipe otherwise
  local name=$1; shift
  [ -f runs/study/$name/gpt.json ] || $M train-gpt --data runs/data/ds_expert --preset 1.2M -o runs/study/$name \
    --threads 1 --steps 2000 --eval-every 0 --quiet $([ -d runs/study/$name/last ] && echo --resume) "$@"
}
ablate() {  # ablate NAME FLAGS...: train runs/study/NAME (train's recipe + FLAGS) and evaluate it, unless its result exists
  local name=$1; shift
  [ -f $R/ablation_$name.json ] && return
  train "$name" "$@"
  run $R/ablation_$name.json --policy gpt:checkpoint=runs/study/$name/gpt.json --episodes 100 --seed 6200
}
ablations() {  # 100 episodes per task, seeds 6200-6299; each against the shipped model on the same seeds
  run $R/ablation_shipped.json --policy gpt:checkpoint=paper --episodes 100 --seed 6200
  # the shipped recipe retrained on the in-process recording of the shipped model's data (its bags are not kept)
  ablate baseline
  # the shipped model (trained with K = 30) run with a shorter context
  run $R/ablation_context_inference.json --policy gpt:checkpoint=paper,context=1 gpt:checkpoint=paper,context=10 gpt:checkpoint=paper,context=20 --episodes 100 --seed 6200
  ablate no_action --no-action-input  # the copycat ablation
  ablate k1_no_action --context 1 --no-action-input  # no history at all
  ablate no_task --no-task-input
  ablate interleaved --layout interleaved
  ablate k1_fair --context 1 --no-action-input --batch-size 1920  # as many predicted steps per batch as K = 30
  ablate k10 --context 10
  ablate k20 --context 20
  ablate no_time --no-time-input
  # the data: the experts' drives (above) against 3x them and 3x + a DAgger round (docs/research/scripts/gpt_clone.sh makes both)
  run $R/ablation_data.json --policy gpt:checkpoint=runs/clone/r0/gpt.json gpt:checkpoint=runs/clone/r1/gpt.json \
    --episodes 100 --seed 6200
}
per_task() {  # one model per task, each trained on its task's episodes only with the same recipe (3x its task's windows)
  for task in left straight right; do
    [ -f $R/ablation_task_$task.json ] && continue
    train task_$task --tasks $task
    run $R/ablation_task_$task.json --policy gpt:checkpoint=runs/study/task_$task/gpt.json --tasks $task \
      --episodes 100 --seed 6200
  done
}
scaling() {  # the presets on the shipped model's data, seed and schedule; 100 episodes per task, seeds 6300-6399
  # the 1.2M run is the paper model's own (mtd_ros/gpt/shipped/paper/PROVENANCE.md): runs/study/1.2M is that run's folder
  for size in 600K 2.4M; do
    [ -f runs/study/$size/gpt.json ] || $M train-gpt --data runs/data/ds_expert --preset $size -o runs/study/$size \
      --threads 1 --steps 2000 --eval-every 500 --quiet $([ -d runs/study/$size/last ] && echo --resume)
  done
  run $R/scaling_600K_1.2M.json --policy gpt:checkpoint=runs/study/600K/gpt.json gpt:checkpoint=paper --episodes 100 --seed 6300
  run $R/scaling_2.4M.json --policy gpt:checkpoint=runs/study/2.4M/gpt.json --episodes 100 --seed 6300
  $M plot training runs/study/600K runs/study/1.2M runs/study/2.4M -o docs/figures/study_scaling_training.png
}
step_cost() {  # seconds per training step of every preset (batch 64, K = 30, CPU): 6 steps each, the last 4 timed
  for size in 600K 1.2M 2.4M 38M 75M; do
    rm -rf runs/study/cost_$size
    $M train-gpt --data runs/data/ds_expert --preset $size -o runs/study/cost_$size --threads "$W" --steps 6 --log-every 2 \
      --eval-every 0 --checkpoint-every 1000 --holdout 0 --quiet > /dev/null
    awk -F, -v s=$size 'NR==2 {t0=$9} NR==4 {printf "%s: %.2f s per step\n", s, ($9 - t0) / 4}' runs/study/cost_$size/log.csv
  done
}
"${@:-generalisation}"
