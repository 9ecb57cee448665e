#!/bin/bash
# rule demonstrations -> BC -> one DAgger round -> BC on both -> PPO fine-tuning
# usage: docs/research/scripts/experts_pipeline.sh left|straight|right   (writes runs/demos/ and runs/warm2/)
T=$1; TEACHER=${2:-rule}; NAME=${3:-rule}
cd "$(dirname "$0")/../../.."  # the repository root
M=.venv/bin/mtd; D=runs/demos; W=runs/warm2
HP="learning_rate=1e-4 n_steps=256 batch_size=64 n_epochs=5 clip_range=0.1"
[ -f $D/$NAME-$T.npz ] || $M collect-demos --task $T --teacher $TEACHER --episodes 200 --seed 2000 -o $D/$NAME-$T.npz --quiet
$M train-expert --task $T --algo ppo-attention --warm-start $D/$NAME-$T.npz --clone-epochs 150 --steps 256 --seed 0 --envs 1 --checkpoint-every 256 --quiet --hp $HP -o $W/$NAME-$T-bc0
$M collect-demos --task $T --teacher $TEACHER --student expert:$T=$W/$NAME-$T-bc0/checkpoints/step_0.json,tasks=$T --beta 0.3 --episodes 100 --seed 3000 -o $D/$NAME-$T-dagger1.npz --quiet
$M train-expert --task $T --algo ppo-attention --warm-start $D/$NAME-$T.npz $D/$NAME-$T-dagger1.npz --clone-epochs 150 --steps 10000 --seed 0 --envs 1 --checkpoint-every 2500 --quiet --hp $HP -o $W/$NAME-$T
