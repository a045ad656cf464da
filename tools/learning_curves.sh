#!/usr/bin/env bash
# Learning curves side by side in wall time: learner variants (the default: 64x64 nets, 4 epochs x
# 16 minibatches; each variant sets what it changes explicitly, so the names stay true when the
# defaults change) against each other, each trained for the same wall-time
# budget, one after the other (so each has the machine to itself), then every permanent checkpoint
# evaluated on the same 1000 random episodes. Shows whether the speed choices cost learning.
#
#   bash tools/learning_curves.sh [MINUTES=6] [OUT=curves] [SEED=1] [ONLY=regex of variant names]
#
# Writes OUT/<variant>/ (otter_train run dirs, evals/iter_N/summary.json) and
# OUT/learning_curves.png. Needs a build (bash scripts/build.sh) and /usr/bin/python3 with
# matplotlib for the plot.
set -euo pipefail
here="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
minutes="${1:-6}"
out="${2:-curves}"
seed="${3:-1}"
only="${4:-.}"
build="${OTTER_BUILD:-$here/build}"
mkdir -p "$out"

# name|otter_train --set arguments (besides the defaults)
all_variants=(
  "4x4_passes|--set ppo.minibatches=4"
  "10x32_passes|--set ppo.epochs=10 --set ppo.minibatches=32"
  "400x300_nets|--set ppo.minibatches=4 --set ppo.actor_hidden=[400,300] --set ppo.critic_hidden=[400,300]"
  "4x16_passes|--set ppo.minibatches=16"
  "4x32_passes|--set ppo.minibatches=32"
  "32_steps|--set ppo.minibatches=4 --set ppo.steps_per_env=32"
)
variants=()
for v in "${all_variants[@]}"; do [[ "${v%%|*}" =~ $only ]] && variants+=("$v"); done

for v in "${variants[@]}"; do
  name="${v%%|*}"
  sets="${v#*|}"
  dir="$out/$name"
  if [[ -f "$dir/checkpoints/latest.pt" ]]; then
    echo "== $name: already trained ($dir), skipping"
  else
    echo "== $name: otter_train --minutes $minutes --seed $seed $sets"
    # shellcheck disable=SC2086  # $sets is a list of arguments
    "$build/otter_train" --minutes "$minutes" --seed "$seed" --run-dir "$dir" \
      --set train.checkpoint_every=1 $sets 2>"$dir.log" || { tail -5 "$dir.log"; exit 1; }
    tail -1 "$dir.log"
  fi
  for ck in "$dir"/checkpoints/iter_*.pt; do
    it="$(basename "$ck" .pt)"
    [[ -f "$dir/evals/$it/summary.json" ]] && continue
    "$build/otter_eval" --policy "$ck" --suite random --episodes 1000 --seed 1 --threads 1 \
      --no-plots --no-trajectories --out "$dir/evals/$it" >/dev/null 2>>"$dir.eval.log"
  done
done

args=()
for v in "${variants[@]}"; do args+=("$out/${v%%|*}=${v%%|*}"); done
if /usr/bin/python3 -c "import matplotlib" 2>/dev/null; then
  /usr/bin/python3 "$here/tools/plot_training.py" --out "$out/learning_curves.png" "${args[@]}"
  echo "plot: $out/learning_curves.png"
fi
/usr/bin/python3 "$here/tools/plot_training.py" --table "${args[@]}"
