#!/usr/bin/env bash
# What experiments/reference_recipe.sh has made so far, packed for the trip back from a GPU machine:
#   bash experiments/reference_collect.sh R OUT
# prints the recipe's progress and writes into OUT: ref.tar.gz (reports, benchmarks, logs, loss curves,
# evaluation tables and videos; no data, no training checkpoints) and the newest weights as bfloat16
# (reference.npz once exported, else the newest stage's latest checkpoint as stage<N>_latest.npz).
set -uo pipefail
R=${1:?usage: reference_collect.sh R OUT}
OUT=${2:?usage: reference_collect.sh R OUT}
PY=${PY:-python3}
mkdir -p "$OUT"
echo "== progress ($(date +%H:%M:%S))"; tail -n 25 "$R/recipe.log" 2>/dev/null
for f in "$R"/logs/gen_*.log "$R"/logs/train_stage*.log "$R"/logs/eval_*.log; do
  [[ -f $f ]] && echo "-- $(basename "$f"): $(tail -c 300 "$f" | tr '\r' '\n' | tail -n 1)"
done
( cd "$R" && find . -maxdepth 1 -type f \( -name '*.md' -o -name '*.json' -o -name '*.txt' -o -name '*.log' \) ;
  find logs -type f 2>/dev/null; find train -maxdepth 2 -type f \( -name log.csv -o -name loss.png \) 2>/dev/null;
  find eval -maxdepth 2 -type f \( -name rows.json -o -name report.md -o -name success.png \) 2>/dev/null;
  ls eval/merged/*.mp4 2>/dev/null | head -n 60 ) > /tmp/collect.list
tar -czf "$OUT/ref.tar.gz" -C "$R" -T /tmp/collect.list 2>/dev/null
if [[ $(stat -c %s "$OUT/ref.tar.gz") -gt 15000000 ]]; then  # too big to come back: no videos
  grep -v '\.mp4$' /tmp/collect.list > /tmp/collect.small; tar -czf "$OUT/ref.tar.gz" -C "$R" -T /tmp/collect.small
fi
if [[ -f "$R/reference.npz" ]]; then
  cp "$R/reference.npz" "$OUT/"
else
  for s in 3 2 1; do
    if ls "$R/train/stage$s"/step_*.npz >/dev/null 2>&1; then
      $PY -m ucag_jax.train.export "$R/train/stage$s" "$OUT/stage${s}_latest.npz" 2>&1 | tail -n 1; break
    fi
  done
fi
ls -la "$OUT"
