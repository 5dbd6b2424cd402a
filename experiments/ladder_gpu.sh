#!/usr/bin/env bash
# One rung of issue 18's ladder on one GPU machine (1 GPU, 16 cores), every phase resumable:
#   data   -> panda demonstrations of TASKS made on the device (the scripted experts in the jitted MJX
#             loop, `generate --device-batch`; GEN_BACKEND=c: WRITE_WORKERS host generators), EPISODES
#             per task at scale 1 (plus the mixture's noisy share), shards from FIRST_PART on (new
#             seeds for a continued run), at most GEN_LIMIT_S
#   train  -> stage 1 of CONFIG without stage 0 or proprio (the best cell of grounded_policy_cpu.md
#             section 8), STEPS x BATCH, LOADER loader processes each caching at most
#             LOADER_CACHE_MB of decoded episodes (12 x 4 GB on a 128 GB host; about 6 MB an
#             episode), at most TRAIN_LIMIT_S (the same command resumes it); INIT_FROM continues a
#             checkpoint (issue 18 item 3; e.g. assets/checkpoints/reference.npz)
#   export -> $R/ladder.npz (float32: bfloat16 rounding cost 10 of 200 pick_cube episodes on the CPU;
#             the analytic translator recorded as the eval mode)
#   eval   -> the single-arm suite's TASKS items, EVAL_EPISODES each, one batch on EVAL_BACKEND
#
#   R=/tmp/ladder TASKS=pick_cube EPISODES=1024 STEPS=8000 bash experiments/ladder_gpu.sh [phase ...]
#
# Default phases: data train export eval. Progress: $R/ladder.log and $R/logs/*.log; the settings go to
# $R/settings.txt. What a caller brings back: $R/ladder.npz, $R/train/stage1/{log,heldout}.csv,
# $R/data_report.md, $R/eval/report.md and rows.json, $R/logs.
set -uo pipefail
cd "$(dirname "$0")/.."
R=$(realpath -m "${R:-runs/ladder}")
DATA=$(realpath -m "${DATA:-$R/data}")
PY=${PY:-python3}
TASKS=${TASKS:-pick_cube,place_cube_on_plate,push_cube,stack_cubes}
EPISODES=${EPISODES:-1024}
FIRST_PART=${FIRST_PART:-0}
GEN_BACKEND=${GEN_BACKEND:-mjx}  # c: the host generators instead (a CPU smoke run)
DEVICE_BATCH=${DEVICE_BATCH:-4096}
WRITE_WORKERS=${WRITE_WORKERS:-12}
GEN_LIMIT_S=${GEN_LIMIT_S:-240}
CONFIG=${CONFIG:-tiny}
BATCH=${BATCH:-128}
STEPS=${STEPS:-8000}
LOADER=${LOADER:-12}
LOADER_CACHE_MB=${LOADER_CACHE_MB:-4096}
TRAIN_LIMIT_S=${TRAIN_LIMIT_S:-300}
INIT_FROM=${INIT_FROM:-}
TRAIN_ARGS=${TRAIN_ARGS:-}
EVAL_EPISODES=${EVAL_EPISODES:-50}
EVAL_BACKEND=${EVAL_BACKEND:-mjx}
EVAL_LIMIT_S=${EVAL_LIMIT_S:-300}
PHASES=${*:-data train export eval}
export PYTHONUNBUFFERED=1 XLA_PYTHON_CLIENT_PREALLOCATE=false
export JAX_COMPILATION_CACHE_DIR=${JAX_COMPILATION_CACHE_DIR:-$R/jax_cache}
mkdir -p "$R/logs"
set | grep -E '^(R|DATA|TASKS|EPISODES|FIRST_PART|GEN_BACKEND|DEVICE_BATCH|WRITE_WORKERS|GEN_LIMIT_S|CONFIG|BATCH|STEPS|LOADER|LOADER_CACHE_MB|TRAIN_LIMIT_S|INIT_FROM|TRAIN_ARGS|EVAL_EPISODES|EVAL_BACKEND|EVAL_LIMIT_S|PHASES)=' \
  > "$R/settings.txt"
git log -1 --format=%H > "$R/commit.txt" 2>/dev/null || true
say() { echo "[ladder $(date -u +%H:%M:%S)] $*" | tee -a "$R/ladder.log"; }
has() { [[ " $PHASES " == *" $1 "* ]]; }
GEN=(--out "$DATA" --embodiments panda --tasks "$TASKS" --episodes "$EPISODES" --first-part "$FIRST_PART")

if has data; then
  say "data: panda $TASKS, $EPISODES episodes a task, device batch $DEVICE_BATCH, at most $GEN_LIMIT_S s"
  t0=$SECONDS
  if [[ $GEN_BACKEND == mjx ]]; then
    how=(--backend mjx --device-batch "$DEVICE_BATCH" --write-workers "$WRITE_WORKERS")
  else
    how=(--backend c --workers "$WRITE_WORKERS")
  fi
  timeout "$GEN_LIMIT_S" $PY -m ucag_jax.data.generate "${GEN[@]}" "${how[@]}" --no-progress > "$R/logs/data.log" 2>&1
  rc=$?
  say "data: exit $rc after $((SECONDS - t0)) s (124: time limit; complete shards are kept, rerun to go on)"
  $PY -m ucag_jax.data.generate "${GEN[@]}" --report 2> "$R/logs/data_report.log" | grep -v "^Failed to import" > "$R/data_report.md"
  tail -n 30 "$R/data_report.md"
fi

if has train; then
  say "train: stage 1, $CONFIG, $STEPS x $BATCH, $LOADER loader processes, at most $TRAIN_LIMIT_S s${INIT_FROM:+, from $INIT_FROM}"
  $PY -m ucag_jax.train --stage 1 --config "$CONFIG" --no-progress --no-tensorboard \
    data_root="$DATA" run_root="$R/train" batch_size="$BATCH" steps="$STEPS" data_workers="$LOADER" \
    data.cache_mb="$LOADER_CACHE_MB" \
    grounding=False "ground_embodiments=('panda',)" eval_every=1000 log_every=50 ckpt_every=500 keep=2 \
    time_limit_s="$TRAIN_LIMIT_S" ${INIT_FROM:+init_from="$INIT_FROM"} $TRAIN_ARGS > "$R/logs/train.log" 2>&1
  rc=$?
  tail -n 4 "$R/logs/train.log"; cat "$R/train/stage1/heldout.csv" 2>/dev/null
  if [[ $rc == 3 ]]; then
    say "train: time limit reached; export and eval go on from its last checkpoint (rerun train to resume it)"
  elif [[ $rc != 0 ]]; then
    say "train exited with $rc"; exit $rc
  fi
fi

if has export; then
  $PY -m ucag_jax.train.export "$R/train/stage1" "$R/ladder.npz" --dtype float32 --eval-mode analytic \
    --why "stage 1 only: the analytic translator (stage 2 not run)" > "$R/logs/export.log" 2>&1 || exit 1
  say "export: $R/ladder.npz ($(du -h "$R/ladder.npz" | cut -f1))"
fi

if has eval; then
  say "eval: single_arm items $TASKS, $EVAL_EPISODES episodes each, $EVAL_BACKEND, at most $EVAL_LIMIT_S s"
  t0=$SECONDS
  timeout "$EVAL_LIMIT_S" $PY -m ucag_jax.eval --ckpt "$R/ladder.npz" --suite single_arm --tasks "$TASKS" \
    --episodes "$EVAL_EPISODES" --backend "$EVAL_BACKEND" --videos 2 --out "$R/eval" > "$R/logs/eval.log" 2>&1
  say "eval: exit $? after $((SECONDS - t0)) s"
  cat "$R/eval/report.md" 2>/dev/null | head -40
fi
say "done"
