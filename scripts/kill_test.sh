#!/usr/bin/env bash
# Crash test of training persistence: SIGKILL otter_train at random moments, resume, repeat.
#
#   bash scripts/kill_test.sh [--kills N] [--iterations N] [--seed S] [--keep]
#
# Trains a short run (64 envs x 64 steps per iteration, --iterations of them (default 30), a
# checkpoint every iteration, one learner worker) once without interruption as the reference, then
# again under N SIGKILLs (default 100; CI runs 10 as the ctest reliability.kill_test), starting
# fresh runs as runs finish and resuming each with `otter_train --resume` after every kill. Kills
# rotate between four moments: during start-up or resume (loading, metrics rewrite), at a random
# time in training, during a checkpoint write (the moment a temporary file of an atomic write
# appears) and at a random time again.
# Checks, failing on any miss:
#   * after every kill, every checkpoint in the run loads as --resume loads it (tools/otter_ckpt);
#   * every run finishes (exit 0), leaving no temporary files;
#   * every finished run equals the uninterrupted one bitwise: the digest of its final checkpoint
#     and of every iter_N.pt (the same set of files), and metrics.csv without its timing columns.
# Environment: BUILD_DIR (default build; otter_train and otter_ckpt are built if missing),
# KILL_DIR (work directory, default a fresh mktemp -d, removed at the end unless --keep).
set -euo pipefail
cd "$(dirname "$0")/.."
usage() { sed -n '2,19p' "$0" | sed 's/^# \{0,1\}//'; }
kills=100 iters=30 seed=1 keep=0
while [[ $# -gt 0 ]]; do
  case "$1" in
    -h|--help) usage; exit 0 ;;
    --kills|--iterations|--seed)
      [[ $# -ge 2 && "$2" =~ ^[0-9]+$ ]] || { echo "kill_test.sh: $1 needs a non-negative integer" >&2; exit 2; }
      case "$1" in --kills) kills=$2 ;; --iterations) iters=$2 ;; --seed) seed=$2 ;; esac
      shift 2 ;;
    --keep) keep=1; shift ;;
    *) echo "kill_test.sh: unknown argument '$1' (see --help)" >&2; exit 2 ;;
  esac
done
[[ $iters -ge 2 ]] || { echo "kill_test.sh: --iterations must be >= 2" >&2; exit 2; }
build="${BUILD_DIR:-build}"
for t in otter_train otter_ckpt; do
  if [[ ! -x "$build/$t" ]]; then
    [[ -f "$build/CMakeCache.txt" ]] || cmake -S . -B "$build" -DCMAKE_BUILD_TYPE=Release >/dev/null
    cmake --build "$build" -j"$(nproc)" --target "$t" >/dev/null
  fi
done
train="$(cd "$build" && pwd)/otter_train" ckpt="$(cd "$build" && pwd)/otter_ckpt"
work="${KILL_DIR:-$(mktemp -d "${TMPDIR:-/tmp}/otter_kill.XXXXXX")}"
mkdir -p "$work"
[[ $keep -eq 1 ]] || trap 'rm -rf "$work"' EXIT
RANDOM=$seed
args=(--envs 64 --total-steps $((iters * 4096)) --seed "$seed" --threads 1 --set train.checkpoint_every=1
      --set train.log_every=1)

# The digest of every checkpoint of a run, one "name digest" line each (fails if one does not load).
digests() {
  local d=$1 f line
  for f in "$d"/checkpoints/*.pt; do
    line=$("$ckpt" "$f") || return 1
    echo "$(basename "$f") ${line##* }"
  done
}
# metrics.csv without the timing columns (wall_s, sps, rollout_s, env_s, update_s, iteration_s,
# inference_s, gae_s): what must repeat bitwise.
metrics() { cut -d, -f1,2,8-22 "$1/metrics.csv"; }

echo "kill_test: reference run, $iters iterations ($work/ref)"
t0=$(date +%s.%N)
"$train" "${args[@]}" --run-dir "$work/ref" >"$work/ref.log" 2>&1 || { cat "$work/ref.log" >&2; exit 1; }
t1=$(date +%s.%N)
ref_digests=$(digests "$work/ref")
ref_metrics=$(metrics "$work/ref")
# Time of one training life: from the start-up line to the end, per iteration.
start_s=$(awk -v a="$t0" -v b="$t1" 'BEGIN { printf "%.3f", (b - a) }')
echo "kill_test: reference took $start_s s; $(echo "$ref_digests" | wc -l) checkpoints"

# Milliseconds to wait after the start-up line in a "random" kill: up to 6 iterations' time.
iter_ms=$(awk -v s="$start_s" -v n="$iters" 'BEGIN { v = int(1000 * s / (n + 4)); if (v < 5) v = 5; print v }')

run=0 delivered=0 unloadable=0 during_write=0 early=0 finished=0 equal=0 lives=0
declare -a failures=()
new_run() { run=$((run + 1)); dir="$work/run$run"; }
new_run
start() {  # start or resume the current run in the background; sets pid
  local mode=(--resume "$dir")
  [[ -f "$dir/checkpoints/latest.pt" ]] || mode=("${args[@]}" --run-dir "$dir")
  lives=$((lives + 1))
  "$train" "${mode[@]}" >>"$dir.log" 2>&1 &
  pid=$!
}
check_finished() {  # the current run exited: it must have finished and equal the reference
  local rc=$1
  if [[ $rc -ne 0 ]]; then
    failures+=("run $run exited with $rc (log $dir.log)"); return
  fi
  finished=$((finished + 1))
  local ok=1 got
  if ! got=$(digests "$dir"); then failures+=("run $run: a checkpoint does not load"); ok=0
  elif [[ "$got" != "$ref_digests" ]]; then
    failures+=("run $run: checkpoints differ from the reference: $(diff <(echo "$ref_digests") <(echo "$got") | tr '\n' ' ')"); ok=0
  fi
  if [[ "$(metrics "$dir")" != "$ref_metrics" ]]; then failures+=("run $run: metrics.csv differs from the reference"); ok=0; fi
  if compgen -G "$dir/checkpoints/.*.tmp.*" >/dev/null || compgen -G "$dir/.*.tmp.*" >/dev/null; then
    failures+=("run $run: temporary files left: $(ls -A "$dir" "$dir/checkpoints" | grep '\.tmp\.' | tr '\n' ' ')"); ok=0
  fi
  [[ $ok -eq 1 ]] && equal=$((equal + 1))
  [[ $keep -eq 1 ]] || rm -rf "$dir" "$dir.log"
  new_run
}

while [[ $delivered -lt $kills ]]; do
  : >>"$dir.log"
  start
  mode=$((delivered % 4))
  # Wait for the moment of this kill's kind, unless the process ends first.
  case $mode in
    0) sleep "$(awk -v r=$RANDOM 'BEGIN { printf "%.3f", 0.6 * r / 32768 }')" ;;  # start-up / resume
    2) while kill -0 "$pid" 2>/dev/null; do  # a checkpoint write in progress
         compgen -G "$dir/checkpoints/.*.tmp.*" >/dev/null && break
       done ;;
    *) lines=$(grep -c "run dir" "$dir.log" || true)  # training: after this life's start-up line
       while kill -0 "$pid" 2>/dev/null && [[ $(grep -c "run dir" "$dir.log" || true) -le $lines ]]; do sleep 0.01; done
       sleep "$(awk -v r=$RANDOM -v ms="$iter_ms" 'BEGIN { printf "%.3f", 6 * ms * r / 32768 / 1000 }')" ;;
  esac
  kill -9 "$pid" 2>/dev/null || true
  rc=0; wait "$pid" 2>/dev/null || rc=$?
  if [[ $rc -eq 137 ]]; then  # killed by our SIGKILL (not a process that had already exited)
    delivered=$((delivered + 1))
    [[ $mode -eq 0 ]] && early=$((early + 1))
    compgen -G "$dir/checkpoints/.*.tmp.*" >/dev/null && during_write=$((during_write + 1))
    for f in "$dir"/checkpoints/*.pt; do
      [[ -e "$f" ]] || continue
      if ! "$ckpt" --quiet "$f" 2>>"$work/unloadable.log"; then
        unloadable=$((unloadable + 1)); failures+=("kill $delivered: $f does not load"); cp "$f" "$work/" || true
      fi
    done
    [[ $((delivered % 10)) -eq 0 ]] &&
      printf '\rkill_test: %d/%d kills, %d runs finished, %d equal' "$delivered" "$kills" "$finished" "$equal"
  else
    check_finished "$rc"
  fi
done
echo
# Let the last run finish without kills.
while [[ -d "$dir" ]]; do
  start
  rc=0; wait "$pid" || rc=$?
  check_finished "$rc"
  [[ $rc -eq 0 ]] || break
done
elapsed=$(awk -v a="$t1" -v b="$(date +%s.%N)" 'BEGIN { printf "%.0f", b - a }')
echo "kill_test: $delivered SIGKILLs ($early during start-up/resume, $during_write during a checkpoint write) over $lives process lives in $elapsed s"
echo "kill_test: $unloadable unloadable checkpoints; $finished runs finished, $equal/$finished bitwise equal to the uninterrupted run"
if [[ ${#failures[@]} -gt 0 || $unloadable -gt 0 || $finished -eq 0 || $equal -ne $finished ]]; then
  printf 'kill_test: FAILED: %s\n' "${failures[@]:-no finished run}" >&2
  exit 1
fi
echo "kill_test: passed"
