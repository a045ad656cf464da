#!/usr/bin/env bash
# PPO, DDPG and TD3 side by side on one task, the same wall-time budget for every run, several seeds
# (issue #12 item 2): each learner at its project defaults, JOBS runs at a time with 2 / JOBS learner
# threads each (2 cores: two runs with one thread each, so every run has one core), every kept
# checkpoint evaluated on the same random episodes, the final policies on the thesis suite and on
# 1000 random episodes, then the learning curves of all runs on one plot and a markdown table.
#
#   bash tools/compare_learners.sh [MINUTES=8] [OUT=runs/compare_case1] [SEEDS="1 2 3"]
#        [CONFIG=configs/case1.toml] [LEARNERS="ppo ddpg td3"] [JOBS=2] [EPISODES=200]
#
# Extra otter_train arguments from the environment, split at spaces: ARGS for every run, PPO_ARGS,
# DDPG_ARGS and TD3_ARGS for one learner's runs (a learner's own keys, e.g. the case-3 recipe's
# PPO_ARGS="--set ppo.ent_coef=0.005"; otter_train refuses one learner's keys given to another).
# The final policies are evaluated on the case's thesis suite, the current grid (cases 3) and 1000
# random episodes, each under the run's own config (so ARGS such as --set dock.collision="fail"
# hold there too).
#
# Writes OUT/<learner>_s<seed>/ (otter_train run dirs; evals/iter_N/summary.json: EPISODES random
# episodes, seed 1; eval_<suite>/: the final checkpoint), OUT/learners.png and OUT/learners.md.
# Needs a build (bash scripts/build.sh) and /usr/bin/python3 (matplotlib for the plot).
set -euo pipefail
here="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
minutes="${1:-8}"
out="${2:-runs/compare_case1}"
seeds="${3:-1 2 3}"
config="${4:-$here/configs/case1.toml}"
learners="${5:-ppo ddpg td3}"
jobs="${6:-2}"
episodes="${7:-200}"
build="${OTTER_BUILD:-$here/build}"
threads=$((2 / jobs > 0 ? 2 / jobs : 1))
case "$(basename "$config")" in
  case1*) suites=(thesis-7.1) ;;
  case2*) suites=(thesis-case2) ;;
  *) suites=(thesis-7.2 current-grid) ;;
esac
mkdir -p "$out"

train_one() {  # learner seed
  local algo="$1" seed="$2" dir="$out/$1_s$2" keep
  if [[ -f "$dir/checkpoints/latest.pt" ]]; then
    echo "== $algo seed $seed: already trained ($dir), skipping"
    return
  fi
  # A kept iter_N.pt every 10 iterations (about 20 s at one thread for each learner): PPO's with a
  # checkpoint every iteration (small), the off-policy learners' apart from their latest.pt, which
  # holds the replay buffer and stays at its default of every 10 iterations.
  if [[ "$algo" == ppo ]]; then keep=(--set train.checkpoint_every=1); else keep=(--set train.keep_every=10); fi
  local own="${algo^^}_ARGS" extra
  # shellcheck disable=SC2206  # split at spaces on purpose
  extra=(${ARGS:-} ${!own:-})
  echo "== $algo seed $seed: otter_train --config $config --algo $algo --minutes $minutes --threads $threads ${extra[*]}"
  "$build/otter_train" --config "$config" --algo "$algo" --minutes "$minutes" --seed "$seed" \
    --threads "$threads" --run-dir "$dir" "${keep[@]}" "${extra[@]}" 2>"$dir.log" ||
    { tail -5 "$dir.log"; return 1; }
  tail -1 "$dir.log"
}

evaluate_one() {  # run dir
  local dir="$1" ck it
  for ck in "$dir"/checkpoints/iter_*.pt; do
    it="$(basename "$ck" .pt)"
    [[ -f "$dir/evals/$it/summary.json" ]] && continue
    "$build/otter_eval" --policy "$ck" --suite random --episodes "$episodes" --seed 1 --threads 1 \
      --no-plots --no-trajectories --out "$dir/evals/$it" >/dev/null 2>>"$dir.eval.log"
  done
  for suite in "${suites[@]}" random; do
    [[ -f "$dir/eval_$suite/summary.json" ]] && continue
    "$build/otter_eval" --policy "$dir/checkpoints/latest.pt" --suite "$suite" --threads 1 \
      --no-trajectories --out "$dir/eval_$suite" >/dev/null 2>>"$dir.eval.log"
  done
}

runs=()
for seed in $seeds; do for algo in $learners; do runs+=("$algo $seed"); done; done
# JOBS at a time, in a fixed order.
for ((i = 0; i < ${#runs[@]}; i += jobs)); do
  pids=()
  for ((j = i; j < i + jobs && j < ${#runs[@]}; j++)); do
    # shellcheck disable=SC2086  # "learner seed"
    train_one ${runs[j]} & pids+=($!)
  done
  for p in "${pids[@]}"; do wait "$p"; done
done
pids=()
for r in "${runs[@]}"; do
  set -- $r
  evaluate_one "$out/$1_s$2" & pids+=($!)
  if ((${#pids[@]} >= 2)); then wait "${pids[0]}"; pids=("${pids[@]:1}"); fi
done
for p in "${pids[@]}"; do wait "$p"; done

args=()
for r in "${runs[@]}"; do set -- $r; args+=("$out/$1_s$2=$1 s$2"); done
suite_args=()
for s in "${suites[@]}"; do suite_args+=(--suite "$s"); done
/usr/bin/python3 "$here/tools/plot_training.py" --learners "${suite_args[@]}" --table "${args[@]}" | tee "$out/learners.md"
if /usr/bin/python3 -c "import matplotlib" 2>/dev/null; then
  /usr/bin/python3 "$here/tools/plot_training.py" --group --episodes "$episodes" --out "$out/learners.png" "${args[@]}"
  echo "plot: $out/learners.png"
fi
