#!/usr/bin/env bash
# Performance regression gate: the env and the learner against the machine's speed, same run.
#
#   bash scripts/perf_gate.sh [--update] [--margin FRACTION] [--runs N]
#
# Runs `otter_bench --summary --baseline` (bench/otter_bench.cpp) N times (default 3) and takes the
# median of each ratio: env_ratio = DockingEnv steps/s over the plain AoS env's (bench/aos_env.hpp,
# same task, envs and threads, windows interleaved) and train_ratio = otter_train's end-to-end
# env steps/s over a fixed LibTorch GEMM's rate measured before and after. Dividing by a baseline
# measured in the same run takes out most of the machine's speed and load; what is left is the
# code's. Fails (exit 1) when a ratio is below the stored one (bench/perf_baseline.txt) by more
# than the margin (default 0.25, i.e. 25 %). --update measures and rewrites the stored ratios
# (commit the file with the change that moved them). Not run by CI's tests: timing on a shared
# machine is noisy; run it on a quiet machine before and after a change that may cost speed.
# Environment: BUILD_DIR (default build; otter_bench is built if missing), PERF_ARGS (extra
# otter_bench arguments, e.g. "--envs 1024 --iterations 2").
set -euo pipefail
cd "$(dirname "$0")/.."
usage() { sed -n '2,16p' "$0" | sed 's/^# \{0,1\}//'; }
update=0 margin=0.25 runs=3
while [[ $# -gt 0 ]]; do
  case "$1" in
    -h|--help) usage; exit 0 ;;
    --update) update=1; shift ;;
    --margin) [[ $# -ge 2 && "$2" =~ ^0?\.[0-9]+$ ]] || { echo "perf_gate.sh: --margin needs a fraction in (0, 1), e.g. 0.25" >&2; exit 2; }
              margin=$2; shift 2 ;;
    --runs) [[ $# -ge 2 && "$2" =~ ^[1-9][0-9]*$ ]] || { echo "perf_gate.sh: --runs needs a positive integer" >&2; exit 2; }
            runs=$2; shift 2 ;;
    *) echo "perf_gate.sh: unknown argument '$1' (see --help)" >&2; exit 2 ;;
  esac
done
dir="${BUILD_DIR:-build}" stored=bench/perf_baseline.txt
if [[ ! -x "$dir/otter_bench" ]]; then
  [[ -f "$dir/CMakeCache.txt" ]] || cmake -S . -B "$dir" -DCMAKE_BUILD_TYPE=Release >/dev/null
  cmake --build "$dir" -j"$(nproc)" --target otter_bench >/dev/null
fi
envs=() trains=()
for ((i = 1; i <= runs; i++)); do
  # shellcheck disable=SC2086
  out=$("$dir/otter_bench" --summary --baseline ${PERF_ARGS:-} 2>"$dir/perf_gate.$i.err") || {
    cat "$dir/perf_gate.$i.err" >&2; exit 1; }
  e=$(sed -n 's/^env_ratio=//p' <<<"$out") t=$(sed -n 's/^train_ratio=//p' <<<"$out")
  [[ -n "$e" && -n "$t" ]] || { echo "perf_gate.sh: otter_bench printed no ratios:" >&2; echo "$out" >&2; exit 1; }
  echo "run $i: env $(sed -n 's/^env_steps_per_second=//p' <<<"$out") / AoS $(sed -n 's/^aos_env_steps_per_second=//p' <<<"$out") env-steps/s = $e;" \
       "train $(sed -n 's/^train_steps_per_second=//p' <<<"$out") env-steps/s / GEMM $(sed -n 's/^gemm_per_second=//p' <<<"$out")/s = $t"
  envs+=("$e") trains+=("$t")
done
median() { printf '%s\n' "$@" | sort -g | awk '{ v[NR] = $1 } END { print v[int((NR + 1) / 2)] }'; }
env_ratio=$(median "${envs[@]}") train_ratio=$(median "${trains[@]}")
echo "median of $runs: env_ratio $env_ratio, train_ratio $train_ratio (load average $(cut -d' ' -f1-3 /proc/loadavg))"
if [[ $update -eq 1 ]]; then
  cat >"$stored" <<EOT
# scripts/perf_gate.sh: ratios to the same run's baselines (otter_bench --summary --baseline),
# median of $runs runs, measured $(date -u +%Y-%m-%d) on $(nproc) cores ($(grep -m1 'model name' /proc/cpuinfo | cut -d: -f2 | sed 's/^ //')),
# load average then $(cut -d' ' -f1-3 /proc/loadavg). Rewrite with: bash scripts/perf_gate.sh --update
env_ratio=$env_ratio
train_ratio=$train_ratio
EOT
  echo "perf_gate.sh: wrote $stored"
  exit 0
fi
[[ -f "$stored" ]] || { echo "perf_gate.sh: no $stored (make it with --update)" >&2; exit 1; }
status=0
for key in env_ratio train_ratio; do
  want=$(sed -n "s/^$key=//p" "$stored")
  [[ -n "$want" ]] || { echo "perf_gate.sh: $stored has no $key" >&2; exit 1; }
  got=$([[ $key == env_ratio ]] && echo "$env_ratio" || echo "$train_ratio")
  if awk -v g="$got" -v w="$want" -v m="$margin" 'BEGIN { exit !(g < w * (1 - m)) }'; then
    echo "perf_gate.sh: FAIL $key $got is below the stored $want by more than $(awk -v m="$margin" 'BEGIN { print 100 * m }') %" >&2
    status=1
  else
    echo "perf_gate.sh: ok   $key $got (stored $want, $(awk -v g="$got" -v w="$want" 'BEGIN { printf "%+.1f", 100 * (g / w - 1) }') %)"
  fi
done
exit $status
