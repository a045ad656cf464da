#!/usr/bin/env bash
# Adversarial soak of the batched env: hostile actions and states for many env steps.
#
#   bash scripts/soak.sh [--steps N] [--envs N] [--threads N]
#
# Runs build/otter_soak (tools/otter_soak.cpp: what it sends and what it checks) over every
# configs/case*.toml with the propeller lag off and on, for N env steps in all (default 1e8; CI
# runs 1e6 as the ctest reliability.soak). Fails on any violation: a non-finite observation,
# reward or reward term, a broken vessel not ended as diverged, a diverged vessel not counted,
# reported and reset, or counters that differ from what was sent. Prints the counts and steps/s.
# Environment: BUILD_DIR (default build; built first if otter_soak is missing).
set -euo pipefail
cd "$(dirname "$0")/.."
usage() { sed -n '2,11p' "$0" | sed 's/^# \{0,1\}//'; }
args=(--steps 1e8)
while [[ $# -gt 0 ]]; do
  case "$1" in
    -h|--help) usage; exit 0 ;;
    --steps|--envs|--threads)
      [[ $# -ge 2 && "$2" =~ ^[0-9.eE+]+$ ]] || { echo "soak.sh: $1 needs a number" >&2; exit 2; }
      args+=("$1" "$2"); shift 2 ;;
    *) echo "soak.sh: unknown argument '$1' (see --help)" >&2; exit 2 ;;
  esac
done
dir="${BUILD_DIR:-build}"
if [[ ! -x "$dir/otter_soak" ]]; then
  [[ -f "$dir/CMakeCache.txt" ]] || cmake -S . -B "$dir" -DCMAKE_BUILD_TYPE=Release >/dev/null
  cmake --build "$dir" -j"$(nproc)" --target otter_soak >/dev/null
fi
configs=()
for c in configs/case*.toml; do configs+=(--config "$c"); done
exec "$dir/otter_soak" "${configs[@]}" "${args[@]}"
