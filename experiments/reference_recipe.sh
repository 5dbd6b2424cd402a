#!/usr/bin/env bash
# The reference checkpoint's recipe on one GPU machine (16 cores, 1 GPU):
#   data   -> the mixture, EPISODES per task and variant, LANES generators of 2 cores each (C physics,
#             rendering on the GPU), each capped at GEN_LIMIT_S (complete shards are kept)
#   bench  -> experiments/bench_train.py (the config's train step, every stage) and
#             experiments/bench_eval.py (the MJX closed loop), on the GPU and the last 4 cores while the
#             generators run, each capped at BENCH_LIMIT_S
#   bench_eval -> experiments/bench_eval.py alone beside the generators (no bench_train), capped at
#             BENCH_LIMIT_S; training waits for it
#   train  -> stages 1-3 of CONFIG (PolicyConfig overrides: POLICY="prior=analytic ..."); each
#             stage's steps are S1/S2/S3 where set, else its time budget (T1/T2/T3 s) x the measured
#             train-step rate / batch (LOADER_BOUND=1: the min of that and the WORKERS-process loader's
#             benchmark); each stage is stopped by time_limit_s = 2 x budget + 60 s at the latest
#   export -> $R/reference.npz (bfloat16 params, python -m ucag_jax.train.export)
#   eval   -> every suite in full (50 episodes an item) on the C backend with the policy on the GPU,
#             EVAL_PARTS processes (python -m ucag_jax.eval --part I/N --claims DIR: a part done with its
#             block takes over the others' unstarted items), then --merge
#
#   bash experiments/reference_recipe.sh [phase ...]      # default: data bench train export eval
#
# Everything goes under $R (default runs/ref); every phase resumes: complete shards, finished stages
# and finished evaluation items are kept. Progress: $R/recipe.log, $R/logs/*.log. Settings are
# environment variables (below); they are written to $R/settings.txt.
#
# The code runs from a copy in $R/src made at the start (SNAPSHOT=0: from the checkout itself), so
# the checkout may change or vanish while the recipe runs (an H100 run of 2026-12-13 lost its stage 3
# when the working tree it ran from was replaced mid-run).
set -uo pipefail
cd "$(dirname "$0")/.."
# Paths given relative to the checkout stay valid after the move to the copy.
R=$(realpath -m "${R:-runs/ref}")
DATA=$(realpath -m "${DATA:-$R/data}")
[[ -n ${JAX_COMPILATION_CACHE_DIR:-} ]] && JAX_COMPILATION_CACHE_DIR=$(realpath -m "$JAX_COMPILATION_CACHE_DIR")
PY=${PY:-python3}; [[ $PY == */* ]] && PY=$(realpath -m "$PY")
if [[ ${SNAPSHOT:-1} == 1 ]]; then
  rel=$(realpath -m --relative-to="$PWD" "$R")
  skip=(--exclude=./runs --exclude=./.venv --exclude=./.git --exclude=./.ref --exclude=./.whl
        --exclude=./assets/checkpoints --exclude='*/__pycache__')
  [[ $rel != ../* ]] && skip+=("--exclude=./$rel")
  rm -rf "$R/src" && mkdir -p "$R/src"
  tar -c "${skip[@]}" -f - . | tar -x -C "$R/src" || exit 1
  cd "$R/src"
fi
export PYTHONPATH="$PWD${PYTHONPATH:+:$PYTHONPATH}" PYTHONUNBUFFERED=1 XLA_PYTHON_CLIENT_PREALLOCATE=false
EPISODES=${EPISODES:-20}
PER_SHARD=${PER_SHARD:-5}
ACTION_NOISE=${ACTION_NOISE:-0}  # rad: noise on the experts' executed arm targets (recovery labels; 0: none)
LANES=${LANES:-6}
GEN_LIMIT_S=${GEN_LIMIT_S:-300}
BENCH_LIMIT_S=${BENCH_LIMIT_S:-420}  # the base train step compiled in 232 s on the H200 run
CONFIG=${CONFIG:-base}
BATCH=${BATCH:-128}
BATCH2=${BATCH2:-256}
WORKERS=${WORKERS:-12}
T1=${T1:-210}
T2=${T2:-60}
T3=${T3:-140}
TRAIN_ARGS=${TRAIN_ARGS:-}
POLICY=${POLICY:-}  # PolicyConfig overrides, key=value ..., for training and both benchmarks
S1=${S1:-}; S2=${S2:-}; S3=${S3:-}  # explicit steps per stage (skip the sizing)
export LOADER_BOUND=${LOADER_BOUND:-0}
EVAL_PARTS=${EVAL_PARTS:-6}
EVAL_LIMIT_S=${EVAL_LIMIT_S:-300}
EVAL_ARGS=${EVAL_ARGS:---suite all --full}
BENCH_EVAL_BATCHES=${BENCH_EVAL_BATCHES:-256,4096,16384}
BENCH_EVAL_STEPS=${BENCH_EVAL_STEPS:-40}  # control steps timed per batch size (the warm-up runs as many)
PHASES=${*:-data bench train export eval}
NCPU=$(nproc)
mkdir -p "$R/logs"
# One persistent compilation cache for every process: a resumed or repeated stage and the evaluation
# parts load what an earlier process compiled. (Not the benchmark's train step: its learning-rate
# schedule, hence its program, differs from each stage's; experiments/results/bench_compile_cpu.md.)
export JAX_COMPILATION_CACHE_DIR=${JAX_COMPILATION_CACHE_DIR:-$R/jax_cache}
rm -f "$R/exit_code"
trap 'echo $? > "$R/exit_code"' EXIT  # a watcher knows the recipe has ended, and how
set | grep -E '^(R|DATA|EPISODES|PER_SHARD|ACTION_NOISE|LANES|GEN_LIMIT_S|BENCH_LIMIT_S|BENCH_EVAL_BATCHES|BENCH_EVAL_STEPS|CONFIG|BATCH|BATCH2|WORKERS|T1|T2|T3|TRAIN_ARGS|POLICY|S1|S2|S3|EVAL_PARTS|EVAL_LIMIT_S|EVAL_ARGS|PHASES|NCPU)=' > "$R/settings.txt"

say() { echo "[recipe $(date +%H:%M:%S)] $*"; }
TASKSET=$(command -v taskset || true)  # pin processes to cores where taskset exists
has() { [[ " $PHASES " == *" $1 "* ]]; }

bench_pids=()
BT=""; [[ $NCPU -ge 8 ]] && BT=$TASKSET  # the benches get cores of their own on a big machine only
read -r -a POLICY_KV <<< "$POLICY"
if has bench; then  # on the last 4 cores, side by side, each finished within the data phase
  say "bench: bench_train ($CONFIG, batch $BATCH) in the background"
  timeout "$BENCH_LIMIT_S" ${BT:+$BT -c "$((NCPU - 4))-$((NCPU - 3))"} $PY experiments/bench_train.py \
    --configs "$CONFIG" --batch "$BATCH" --steps 20 --json "$R/bench_train.json" --set "${POLICY_KV[@]}" \
    > "$R/bench_train.md" 2> "$R/logs/bench_train.log" &
  bench_pids+=($!)
fi
if has bench || has bench_eval; then
  # beside bench_train: the last 2 cores; alone: every core the generators leave (XLA compiles in parallel)
  EC="$((NCPU - 2))-$((NCPU - 1))"; has bench || EC="$(( (2 * LANES) % NCPU ))-$((NCPU - 1))"
  say "bench: bench_eval (mjx, $BENCH_EVAL_BATCHES) in the background${BT:+, cores $EC}"
  timeout "$BENCH_LIMIT_S" ${BT:+$BT -c "$EC"} $PY experiments/bench_eval.py \
    --backend mjx --config "$CONFIG" --size 64 --batches "$BENCH_EVAL_BATCHES" --steps "$BENCH_EVAL_STEPS" --set "${POLICY_KV[@]}" \
    > "$R/bench_eval_mjx.md" 2> "$R/logs/bench_eval.log" &
  bench_pids+=($!)
fi

if has data; then
  say "data: $EPISODES episodes per task and variant into $DATA, $LANES generators, at most $GEN_LIMIT_S s"
  for ((i = 0; i < LANES; i++)); do
    timeout "$GEN_LIMIT_S" ${TASKSET:+$TASKSET -c "$(( (2 * i) % NCPU )),$(( (2 * i + 1) % NCPU ))"} $PY -m ucag_jax.data.generate --out "$DATA" \
      --episodes "$EPISODES" --per-shard "$PER_SHARD" --backend c --no-progress --part "$i/$LANES" \
      --action-noise "$ACTION_NOISE" \
      > "$R/logs/gen_$i.log" 2>&1 &
  done
  gen_pids=$(jobs -p); for p in "${bench_pids[@]}"; do gen_pids=$(echo "$gen_pids" | grep -v "^$p$"); done
  wait $gen_pids
  $PY -m ucag_jax.data.generate --out "$DATA" --episodes "$EPISODES" --per-shard "$PER_SHARD" --report \
    > "$R/data_report.md" 2> "$R/logs/data_report.log"
  say "data done: $(grep -c '\.h5' "$DATA/index.json" 2>/dev/null || echo '?') index lines"; cat "$R/data_report.md"
fi

if [[ ${#bench_pids[@]} -gt 0 ]]; then
  say "waiting for the benchmarks"; wait "${bench_pids[@]}"; cat "$R/bench_train.md" "$R/bench_eval_mjx.md"
fi

if has train; then
  if [[ -z $S1 || -z $S2 || -z $S3 || $LOADER_BOUND == 1 ]]; then  # the loader's rate sizes the steps
    $PY experiments/bench_train.py --configs "$CONFIG" --stages "" --batch "$BATCH" --data "$DATA" \
      --workers "$WORKERS" --json "$R/bench_loader.json" > "$R/bench_loader.md" 2> "$R/logs/bench_loader.log"
    cat "$R/bench_loader.md"
  fi
  read -r Z1 Z2 Z3 < <($PY - "$R" "$WORKERS" "$T1" "$T2" "$T3" "$BATCH" "$BATCH2" <<'EOF'
import json, os, sys
r, w, t1, t2, t3, b, b2 = sys.argv[1], sys.argv[2], *map(float, sys.argv[3:8])
def load(name):
  p = os.path.join(r, name)
  return json.load(open(p)) if os.path.exists(p) else {}
comp = {row["stage"]: row["samples_s"] for row in load("bench_train.json").get("rows", [])}
feed = load("bench_loader.json").get("loader_samples_s", {}).get(f"{w} workers", 500.0)
# The loader's short benchmark understates the workers in training (H200 run of 2026-12-13: 525
# samples/s benchmarked, ~5,600 in log.csv), so it bounds the steps only with LOADER_BOUND=1;
# time_limit_s guards each stage either way. A stage the benchmark did not reach uses stage 1's rate.
bound = os.environ.get("LOADER_BOUND", "0") == "1"
out = []
for stage, t, batch in ((1, t1, b), (2, t2, b2), (3, t3, b)):
  step_rate = comp.get(stage, comp.get(1, 500.0))
  rate = 0.8 * (min(step_rate, feed) if bound else step_rate)  # 20 % margin: logging, checkpoints, the first steps
  out.append(max(50, int(t * rate / batch)))
print(*out)
EOF
)
  S1=${S1:-$Z1}; S2=${S2:-$Z2}; S3=${S3:-$Z3}
  say "train: $CONFIG ${POLICY:+($POLICY) }steps $S1 / $S2 / $S3 (budgets $T1 / $T2 / $T3 s), $WORKERS loader workers"
  for s in 1 2 3; do
    steps_var="S$s"; t_var="T$s"; b=$BATCH; [[ $s == 2 ]] && b=$BATCH2
    $PY -m ucag_jax.train --stage $s --config "$CONFIG" --no-progress --no-tensorboard \
      steps=${!steps_var} batch_size=$b data_root="$DATA" run_root="$R/train" data_workers=$WORKERS \
      time_limit_s=$(( ${!t_var} * 2 + 60 )) log_every=25 ckpt_every=500 ${POLICY_KV[@]/#/policy.} $TRAIN_ARGS \
      > "$R/logs/train_stage$s.log" 2>&1
    rc=$?
    tail -n 3 "$R/logs/train_stage$s.log"
    if [[ $rc != 0 ]]; then say "stage $s exited with $rc (3: time limit; rerun this script to resume)"; exit $rc; fi
  done
fi

if has export; then
  $PY -m ucag_jax.train.export "$R/train/stage3" "$R/reference.npz" || exit 1
fi

if has eval; then
  say "eval: $EVAL_ARGS, $EVAL_PARTS parts, at most $EVAL_LIMIT_S s"
  per=$((NCPU / EVAL_PARTS)); [[ $per -lt 1 ]] && per=1
  rm -rf "$R/eval/claims"  # the parts share the items through it (a part done early takes over unstarted ones)
  for ((i = 0; i < EVAL_PARTS; i++)); do
    lo=$(( (i * per) % NCPU )); hi=$(( lo + per - 1 ))
    timeout "$EVAL_LIMIT_S" ${TASKSET:+$TASKSET -c "$lo-$hi"} $PY -m ucag_jax.eval --ckpt "$R/reference.npz" --backend c \
      $EVAL_ARGS --videos 1 --part "$i/$EVAL_PARTS" --claims "$R/eval/claims" --out "$R/eval/part$i" > "$R/logs/eval_$i.log" 2>&1 &
  done
  wait
  parts=(); for ((i = 0; i < EVAL_PARTS; i++)); do
    if [[ -f "$R/eval/part$i/rows.json" ]]; then parts+=("$R/eval/part$i"); else say "eval part $i: no results"; fi
    grep -q "^report:" "$R/logs/eval_$i.log" || say "eval part $i did not finish (time limit?): its rows.json holds the items it finished"
  done
  if [[ ${#parts[@]} -gt 0 ]]; then
    $PY -m ucag_jax.eval --merge "${parts[@]}" --out "$R/eval/merged" > "$R/eval_report.md" 2>&1
    cat "$R/eval_report.md"
  fi
fi
say "done"
