#!/usr/bin/env bash
# The reference evaluations of the vertical slice: random and rule-based, 200 greedy
# episodes from seed 10000, both scenarios, medium density, plus --obstacle and the low
# and high densities. Resumable: a condition whose eval_summary.json exists is skipped.
# Usage: benchmarks/reference_grid.sh [EPISODES] [JOBS]
set -euo pipefail
cd "$(dirname "$0")/.."
EPISODES=${1:-200}
JOBS=${2:-2}
BIN=${BIN:-.venv/bin}
jobs_list=()
for scenario in cut-in cut-out; do
  for method in rule-based random; do
    for condition in medium obstacle low high; do
      jobs_list+=("$scenario $method $condition")
    done
  done
done
run_one() {
  read -r scenario method condition <<<"$1"
  out="results/reference/$scenario/$method/$condition"
  [ -f "$out/eval_summary.json" ] && return 0
  rm -rf "$out"  # an unfinished evaluation starts again
  case "$condition" in
    obstacle) extra=(--density medium --obstacle) ;;
    *) extra=(--density "$condition") ;;
  esac
  nice -n 10 "$BIN/rampbench" evaluate --method "$method" --scenario "$scenario" \
    --episodes "$EPISODES" --seed 10000 "${extra[@]}" --out "$out" --json >/dev/null
  echo "done: $out"
}
export -f run_one
export EPISODES BIN
printf '%s\n' "${jobs_list[@]}" | xargs -P "$JOBS" -I{} bash -c 'run_one "$@"' _ {}
