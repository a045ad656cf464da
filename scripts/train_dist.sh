#!/usr/bin/env bash
# Data-parallel otter_train (PPO over c10d Gloo; docs/training.md, "Across processes and machines").
#
#   bash scripts/train_dist.sh --nproc 2 -- --envs 2048 --total-steps 200000000 --seed 1 --threads 1
#       starts 2 ranks on this host (rank 0 writes the run directory; logs of the others in
#       <run dir>.rank<R>.log, or /tmp when there is no --run-dir), forwards SIGINT/SIGTERM to every
#       rank, waits for all and exits with the first failing rank's status (0 if all finished).
#   bash scripts/train_dist.sh --nnodes 4 --nproc 8 --master-addr 10.0.0.1 --print -- ARGS...
#       prints the commands to run on each host instead (the same variables torchrun would set).
#   bash scripts/train_dist.sh --nproc 2 -- --resume runs/<dir> --threads 1    # restart a job
#
# Every rank gets the same otter_train arguments; --envs is per rank (the job has nproc x nnodes
# times as many). Each rank needs a core of its own (use --threads 1 per rank on small machines).
set -euo pipefail

usage() { sed -n '2,14p' "$0" | sed 's/^# \{0,1\}//'; }

NPROC=1 NNODES=1 NODE_RANK=0 MASTER_ADDR=${MASTER_ADDR:-127.0.0.1} MASTER_PORT=${MASTER_PORT:-29500} PRINT=0
EXE=${OTTER_TRAIN:-}
while [ $# -gt 0 ]; do
  case "$1" in
    --nproc) NPROC=$2; shift 2 ;;
    --nnodes) NNODES=$2; shift 2 ;;
    --node-rank) NODE_RANK=$2; shift 2 ;;
    --master-addr) MASTER_ADDR=$2; shift 2 ;;
    --master-port) MASTER_PORT=$2; shift 2 ;;
    --exe) EXE=$2; shift 2 ;;
    --print) PRINT=1; shift ;;
    -h|--help) usage; exit 0 ;;
    --) shift; break ;;
    *) echo "train_dist.sh: unknown option $1 (otter_train's own arguments go after --)" >&2; exit 1 ;;
  esac
done
ARGS=("$@")
for v in NPROC NNODES NODE_RANK MASTER_PORT; do
  [[ ${!v} =~ ^[0-9]+$ ]] || { echo "train_dist.sh: --${v,,} must be a number" >&2; exit 1; }
done
[ "$NPROC" -ge 1 ] && [ "$NNODES" -ge 1 ] && [ "$NODE_RANK" -lt "$NNODES" ] ||
  { echo "train_dist.sh: need nproc >= 1, nnodes >= 1, 0 <= node-rank < nnodes" >&2; exit 1; }
WORLD=$((NPROC * NNODES))
ROOT=$(cd "$(dirname "$0")/.." && pwd)
[ -n "$EXE" ] || EXE=$ROOT/build/otter_train

quote() { printf '%q ' "$@"; }

if [ "$PRINT" = 1 ]; then
  echo "# $WORLD ranks: $NNODES host(s) x $NPROC; rank 0 (on the first host, $MASTER_ADDR) serves the rendezvous on port $MASTER_PORT"
  echo "# and writes the run directory. Set GLOO_SOCKET_IFNAME=<interface> where the host name does not resolve to the right one."
  for ((n = 0; n < NNODES; n++)); do
    echo "# host $n:"
    for ((l = 0; l < NPROC; l++)); do
      r=$((n * NPROC + l))
      echo "MASTER_ADDR=$MASTER_ADDR MASTER_PORT=$MASTER_PORT WORLD_SIZE=$WORLD RANK=$r LOCAL_RANK=$l OMP_NUM_THREADS=1 $(quote "$EXE" "${ARGS[@]}")&"
    done
    echo "wait"
  done
  exit 0
fi

[ -x "$EXE" ] || { echo "train_dist.sh: $EXE not built (bash scripts/build.sh, or --exe PATH)" >&2; exit 1; }
# Where the other ranks' logs go: beside the run directory when there is one.
LOGBASE=/tmp/otter_train_dist.$$
for ((i = 0; i < ${#ARGS[@]}; i++)); do
  case "${ARGS[$i]}" in --run-dir|--resume) LOGBASE=${ARGS[$((i + 1))]%/} ;; esac
done

PIDS=()
stop() { for p in "${PIDS[@]}"; do kill -"$1" "$p" 2>/dev/null || true; done; }
trap 'stop INT' INT
trap 'stop TERM' TERM
for ((l = 0; l < NPROC; l++)); do
  r=$((NODE_RANK * NPROC + l))
  if [ "$r" = 0 ]; then
    MASTER_ADDR=$MASTER_ADDR MASTER_PORT=$MASTER_PORT WORLD_SIZE=$WORLD RANK=$r LOCAL_RANK=$l OMP_NUM_THREADS=1 \
      "$EXE" "${ARGS[@]}" &
  else
    MASTER_ADDR=$MASTER_ADDR MASTER_PORT=$MASTER_PORT WORLD_SIZE=$WORLD RANK=$r LOCAL_RANK=$l OMP_NUM_THREADS=1 \
      "$EXE" "${ARGS[@]}" > "$LOGBASE.rank$r.log" 2>&1 &
    echo "train_dist.sh: rank $r (pid $!) logs to $LOGBASE.rank$r.log" >&2
  fi
  PIDS+=($!)
done
status=0
for p in "${PIDS[@]}"; do
  while true; do
    set +e
    wait "$p"
    s=$?
    set -e
    # wait returns > 128 when a trapped signal interrupts it; the rank is still running then.
    if [ "$s" -gt 128 ] && kill -0 "$p" 2>/dev/null; then continue; fi
    break
  done
  [ "$s" != 0 ] && [ "$status" = 0 ] && status=$s
done
exit "$status"
