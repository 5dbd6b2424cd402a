#!/usr/bin/env bash
# The grounded-policy ablation (issue 21, item 7) on one machine: single-arm data, then per variant
# stage 1 at equal updates, the held-out probe (experiments/grounding_probe.py) and closed-loop
# panda pick_cube (C backend, the analytic translator on the predicted motion, suite seeds).
#
#   bash experiments/grounded_ablation.sh [phase ...]   # default: data ground <every variant>
#   bash experiments/grounded_ablation.sh parallel      # data beside stage 0, then every variant at once
#                                                       # (one GPU machine call: nothing is kept between calls)
#
# Phases: data (panda pick_cube + the other panda tasks, the default mixture's noise settings),
# ground (stage 0 of the conv backbone on panda renders), then one phase per variant name:
#   conv            conv backbone, no proprio, from the shared stage 0 (init_from)   (the default)
#   conv_proprio    conv backbone, proprio into the motion head, from the shared stage 0
#   conv_hand       conv backbone, only the gripper's proprio (proprio_blocks=hands), from the shared stage 0
#   conv_noground   conv backbone, no proprio, no stage 0 (only the demonstrations' layouts)
#   vit             ViT backbone, no proprio, no stage 0
#   vit_proprio     ViT backbone, proprio (the shipped configuration's shape), no stage 0
#   conv_ground40   conv backbone, no proprio, from a stage 0 on only $LAYOUTS_SMALL layouts a task
#                   (phase ground40 trains that stage 0)
# DATA= an existing store (skips the data phase's generation) and GROUND= an existing stage-0 run
# directory (instead of the ground phase's) let a small machine reuse what it already made.
# Every phase resumes (complete shards and finished stages are kept). Results: $R/results/<variant>/
# (probe.json, probe.md, eval/report.md). Settings: environment variables below.
set -uo pipefail
cd "$(dirname "$0")/.."
R=$(realpath -m "${R:-runs/ablation}")
PY=${PY:-python3}
LANES=${LANES:-8}
PICK=${PICK:-160}        # panda pick_cube demonstrations
OTHER=${OTHER:-24}       # each other panda task
LAYOUTS=${LAYOUTS:-1000} # stage-0 renders per panda task
LAYOUTS_SMALL=${LAYOUTS_SMALL:-40}  # the ground40 phase's
DATA=$(realpath -m "${DATA:-$R/data}")
GROUND=$(realpath -m "${GROUND:-$R/train/ground/stage0}")
S0=${S0:-1500}
S1=${S1:-1500}
BATCH=${BATCH:-64}
WORKERS=${WORKERS:-6}
EVAL_EPISODES=${EVAL_EPISODES:-20}
PHASE_LIMIT_S=${PHASE_LIMIT_S:-400}
export PYTHONUNBUFFERED=1 XLA_PYTHON_CLIENT_PREALLOCATE=false
mkdir -p "$R/logs" "$R/results"
log() { echo "[ablation $(date +%H:%M:%S)] $*" | tee -a "$R/ablation.log"; }

data() {
  if [[ $DATA != "$R/data" ]]; then log "data: using the store $DATA"; return 0; fi
  log "data: panda pick_cube x $PICK, other panda tasks x $OTHER, $LANES lanes"
  local pids=() ts
  for i in $(seq 0 $((LANES - 1))); do
    ts=""; command -v taskset > /dev/null && ts="taskset -c $((i % $(nproc)))"  # one core a lane
    ( $ts $PY -m ucag_jax.data.generate --out "$R/data" --embodiments panda --tasks pick_cube --episodes "$PICK" \
        --backend c --no-progress --part "$i/$LANES" > "$R/logs/data_pick_$i.log" 2>&1
      [[ $OTHER -gt 0 ]] && $ts $PY -m ucag_jax.data.generate --out "$R/data" --embodiments panda \
        --tasks place_cube_on_plate,push_cube,stack_cubes --episodes "$OTHER" --backend c --no-progress \
        --part "$i/$LANES" > "$R/logs/data_other_$i.log" 2>&1 ) &
    pids+=($!)
  done
  wait "${pids[@]}"
  $PY -m ucag_jax.data.generate --out "$R/data" --report 2>&1 | tail -20 | tee -a "$R/ablation.log"
}

EVAL_EVERY=${EVAL_EVERY:-500}
common=(--config tiny --no-progress --no-tensorboard "data_root=$DATA" "batch_size=$BATCH"
        "data_workers=$WORKERS" "time_limit_s=$PHASE_LIMIT_S" "ground_embodiments=('panda',)"
        "eval_every=$EVAL_EVERY")

ground() {
  if [[ $GROUND != "$R/train/ground/stage0" ]]; then log "stage 0: using $GROUND"; return 0; fi
  log "stage 0: $LAYOUTS layouts per panda task, $S0 steps"
  timeout $((PHASE_LIMIT_S + 120)) $PY -m ucag_jax.train --stage 0 "${common[@]}" "run_root=$R/train/ground" \
    "steps=$S0" "ground_layouts=$LAYOUTS" > "$R/logs/ground.log" 2>&1
  log "stage 0 exit $?: $(tail -1 "$R/logs/ground.log")"
}

ground40() {
  log "stage 0: $LAYOUTS_SMALL layouts per panda task, $S0 steps"
  timeout $((PHASE_LIMIT_S + 120)) $PY -m ucag_jax.train --stage 0 "${common[@]}" "run_root=$R/train/ground40" \
    "steps=$S0" "ground_layouts=$LAYOUTS_SMALL" > "$R/logs/ground40.log" 2>&1
  log "stage 0 ($LAYOUTS_SMALL layouts) exit $?: $(tail -1 "$R/logs/ground40.log")"
}

variant() {
  local name=$1; shift
  local root="$R/train/$name" out="$R/results/$name"
  mkdir -p "$root" "$out"
  log "$name: stage 1, $S1 steps ($*)"
  timeout $((PHASE_LIMIT_S + 120)) $PY -m ucag_jax.train --stage 1 "${common[@]}" "run_root=$root" "steps=$S1" \
    "$@" > "$R/logs/$name.log" 2>&1
  log "$name stage 1 exit $?: $(tail -1 "$R/logs/$name.log")"
  $PY experiments/grounding_probe.py --ckpt "$root/stage1" --embodiments panda --renders 40 \
    --motion panda:pick_cube --episodes 20 --data "$DATA" --json "$out/probe.json" > "$out/probe.md" \
    2> "$R/logs/${name}_probe.log"
  log "$name probe exit $?"
  $PY -m ucag_jax.eval --ckpt "$root/stage1" --suite single_arm --tasks pick_cube --episodes "$EVAL_EPISODES" \
    --backend c --mode analytic --videos 2 --out "$out/eval" > "$R/logs/${name}_eval.log" 2>&1
  log "$name eval exit $?: $(grep -m1 -A3 'pick_cube' "$out/eval/report.md" 2>/dev/null | head -2 | tr '\n' ' ')"
}

run_phase() {
  case $1 in
    data) data ;;
    ground) ground ;;
    ground40) ground40 ;;
    conv) variant conv "init_from=$GROUND" ;;
    conv_ground40) variant conv_ground40 "init_from=$R/train/ground40/stage0" ;;
    conv_proprio) variant conv_proprio "init_from=$GROUND" use_proprio=True ;;
    conv_hand) variant conv_hand "init_from=$GROUND" use_proprio=True \
      "proprio_blocks=('left_hand','right_hand')" ;;
    conv_noground) variant conv_noground grounding=False ;;
    vit) variant vit grounding=False backbone=vit ;;
    vit_proprio) variant vit_proprio grounding=False backbone=vit use_proprio=True ;;
    parallel) parallel ;;
    *) log "unknown phase $1"; return 2 ;;
  esac
}

parallel() {
  log "parallel: data and stage 0 side by side, then ${VARIANTS:-conv conv_proprio conv_noground vit_proprio}"
  data & local d=$!
  ground & local g=$!
  local g40=()
  [[ " ${VARIANTS:-} " == *" conv_ground40 "* ]] && { ground40 & g40=($!); }
  wait $d $g "${g40[@]}"
  local pids=()
  for v in ${VARIANTS:-conv conv_proprio conv_noground vit_proprio}; do run_phase "$v" & pids+=($!); done
  wait "${pids[@]}"
  log "parallel: done"
}

phases=("$@")
[[ ${#phases[@]} == 0 ]] && phases=(data ground conv conv_hand conv_proprio conv_noground vit vit_proprio)
for p in "${phases[@]}"; do run_phase "$p"; done
