#!/bin/bash
# One curve run of the regime experiment in world version 2 (docs/results/regime2/README.md), resumable:
# trains RUN for EPOCHS epochs with a checkpoint every half epoch and, beside it, evaluates each
# checkpoint as it appears (alfredmat curve: both whole validation folds and the 2,000-annotation fit; one
# thread). Stop it with SIGTERM to the training (it saves the step in progress); rerun the same command to go on.
#
#   [EPOCHS=6] [THREADS=1] docs/results/regime2/curve_run.sh ROOT RUN [train options: --perturb none | --perturb l,g,s --alpha 7]
#
# EPOCHS: how far to train (6: the paper's; MAT's curve runs to the budget, see the page); THREADS: the training's
# threads (the curve evaluation always has one).
#
# Run from a worktree at the page's commit, with .venv and runs/ beside it; the shards go to runs/shards-w2.
set -euo pipefail
ROOT=$1 RUN=$2
shift 2
EPOCHS=${EPOCHS:-6} THREADS=${THREADS:-1}
PY=.venv/bin/python
export OMP_NUM_THREADS=1 MKL_NUM_THREADS=1
[ -f runs/shards-w2/train/manifest.json ] || $PY -m alfredmat preprocess --alfred-root "$ROOT" --out runs/shards-w2
resume=""
[ -f "$RUN/config.toml" ] && resume="--resume"
OMP_NUM_THREADS=$THREADS MKL_NUM_THREADS=$THREADS $PY -m alfredmat train --shards runs/shards-w2/train --out "$RUN" \
  --seed 0 --lm minilm --lm-frozen --batch-size 4 --lr 5e-4 --epochs "$EPOCHS" --checkpoint-every 2628 --no-progress \
  $resume "$@" &
trainer=$!
trap 'kill -TERM $trainer 2>/dev/null' TERM INT
while true; do
  alive=1
  kill -0 $trainer 2>/dev/null || alive=0
  if ls "$RUN"/checkpoints/step_* > /dev/null 2>&1; then
    $PY -m alfredmat curve --run "$RUN" --alfred-root "$ROOT"
  fi
  [ $alive = 0 ] && break
  sleep 120
done
wait $trainer
