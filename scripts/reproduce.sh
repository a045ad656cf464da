#!/usr/bin/env bash
# Regenerate a shipped policy from scratch with its recipe, for one or more seeds, and print its
# rows of the README's results tables (docs/training.md explains the recipes).
#
#   bash scripts/reproduce.sh POLICY [SEED ...]       (default seeds: 1 2 3 4 5)
#   POLICY: case1 | case2 | case3_dvl | case3_unknown | case3_solid | case3_robust | case1_td3 | case1_ddpg
#
# Per seed: otter_train with the recipe into $OUT/POLICY/seed_S (skipped when that run already
# finished; an interrupted run with a checkpoint is resumed bit for bit; case3_solid trains in two
# phases, case3_robust in seven, phase k in $OUT/POLICY/seed_S.phaseK and the last in
# $OUT/POLICY/seed_S, each warm-started from the one before's final checkpoint with a fresh
# optimiser), then deterministic
# otter_eval of its final checkpoint on the policy's thesis suite,
# `random` (the suite's default seed 1), `current-grid` (case 3; case3_robust: also `faults`, and
# every suite clean as docs/training.md evaluates it), and 1000 fresh random episodes
# drawn with seed 1000 + S that no suite lists, and 10 000 validation episodes drawn with seed 7
# (the shipping choice; no table reports them). The small results of each seed (evaluation
# summaries, time to 95 %, learning curve, budget, resolved config) are recorded in
# results/seeds/POLICY/seed_S, which the repository keeps; tools/seed_table.py prints mean and
# worst success over the recorded seeds with Wilson intervals.
# SHIP=best copies to models/POLICY.pt the final checkpoint of the recorded seed that docks the
# most validation episodes (ties: the lower seed; kept if it is the shipped one); SHIP=S: seed S.
# The off-policy policies ship their final iter_N.pt (the policy; latest.pt adds the replay buffer).
# Environment: OUT (default runs/reproduce), BUILD_DIR (default build), THREADS (learner
# workers, default the recipe's: 2 for PPO, 1 for DDPG and TD3; another count trains other bits), KERNEL (PPO's
# ppo.kernel, default torch: the kernel of the recorded seeds; fused is faster, other bits), RECORD (default
# results/seeds; empty: do not record), SMOKE_STEPS (a smoke run of the whole script, as CI does:
# the recipe with this step budget instead of its own; nothing is recorded or shipped).
set -euo pipefail
cd "$(dirname "$0")/.."
usage() { sed -n '2,/^set -euo/{/^set -euo/d;p}' "$0" | sed 's/^# \{0,1\}//'; }
[[ $# -ge 1 ]] || { usage >&2; exit 2; }
[[ "$1" == "-h" || "$1" == "--help" ]] && { usage; exit 0; }
policy="$1"
shift
seeds=("$@")
[[ ${#seeds[@]} -gt 0 ]] || seeds=(1 2 3 4 5)
build="${BUILD_DIR:-build}"
out="${OUT:-runs/reproduce}"
record="${RECORD-results/seeds}"
smoke="${SMOKE_STEPS:-}"
if [[ -n "$smoke" ]]; then
  [[ "$smoke" =~ ^[1-9][0-9]*$ ]] || { echo "reproduce.sh: SMOKE_STEPS must be a positive integer, not '$smoke'" >&2; exit 2; }
  [[ -z "${SHIP:-}" ]] || { echo "reproduce.sh: a smoke run (SMOKE_STEPS) ships nothing; unset SHIP" >&2; exit 2; }
  record=""
fi

# The recipes: task file, learner settings and budget. One line each; the README quotes them.
# phases (case3_solid, case3_robust): the runs after the first, each warm-started from the one
# before's final checkpoint, with the recipe, every change listed up to it (one string of
# arguments per phase, cumulative) and its budget phase_steps. eval_args: added to every
# evaluation of the policy.
phases=() phase_steps=() eval_args=()
# case3_robust (docs/training.md, "A robust policy from the clean one" and "Navigation through the
# dropouts"): case3_solid's two phases, then every condition of issue #14 on (e1), the validity
# flags and shaft speeds observed (e3), dead reckoning (e7), a desired speed of 0.15 m/s at the
# dock (f1), the navigation filter and current directions widened to 105-255 deg (n3). Those five
# were trained with the fused kernels. Evaluated clean (faults, the randomised model and the
# varying current off, the propeller lag kept), and under faults; the random draws' directions are
# the tables' 120-240 deg.
robust_on='--set faults.enabled=true --set current.model="gauss-markov" --set randomize.enabled=true --set sim.propeller="lag" --set ppo.kernel="fused"'
case "$policy" in
  case1)         recipe=(--config configs/case1.toml --total-steps 300000000);         suites=(thesis-7.1 random) ;;
  case2)         recipe=(--config configs/case2.toml --total-steps 200000000);         suites=(thesis-case2 random) ;;
  case3_dvl)     recipe=(--config configs/case3_dvl.toml --total-steps 200000000 --set ppo.ent_coef=0.005);     suites=(thesis-7.2 current-grid random) ;;
  case3_unknown) recipe=(--config configs/case3_unknown.toml --total-steps 200000000 --set ppo.ent_coef=0.005); suites=(thesis-7.2 current-grid random) ;;
  case3_solid)   recipe=(--config configs/case3_dvl.toml --total-steps 200000000 --set ppo.ent_coef=0.005 --set 'dock.collision="fail"' --set dock.berth_docks=true --set current.speed_max=0.6 --set ppo.mirror=true)
                 phases=("--set ppo.lr=1e-4") phase_steps=(100000000);                     suites=(thesis-7.2 current-grid random) ;;
  case3_robust)  recipe=(--config configs/case3_dvl.toml --total-steps 200000000 --set ppo.ent_coef=0.005 --set 'dock.collision="fail"' --set dock.berth_docks=true --set current.speed_max=0.6 --set ppo.mirror=true)
                 phases=("--set ppo.lr=1e-4" "$robust_on" "--set obs.valid_flags=true --set obs.shaft_speeds=true"
                         "--set obs.dead_reckoning=true" "--set reward.u_d_near=0.15"
                         "--set obs.nav_filter_tau_s=0.5 --set obs.nav_gate_m=1.0 --set current.dir_min_deg=105 --set current.dir_max_deg=255")
                 phase_steps=(100000000 100000000 100000000 100000000 100000000 100000000)
                 eval_args=(--set faults.enabled=false --set randomize.enabled=false --set 'current.model="constant"'
                            --set current.dir_min_deg=120 --set current.dir_max_deg=240)
                 suites=(thesis-7.2 current-grid faults random) ;;
  case1_td3)     recipe=(--config configs/case1.toml --algo td3 --total-steps 20000000);  suites=(thesis-7.1 random) ;;
  case1_ddpg)    recipe=(--config configs/case1.toml --algo ddpg --total-steps 20000000); suites=(thesis-7.1 random) ;;
  *) echo "reproduce.sh: unknown policy '$policy' (case1, case2, case3_dvl, case3_unknown, case3_solid, case3_robust, case1_td3, case1_ddpg)" >&2; exit 2 ;;
esac
off_policy=0
[[ "${recipe[*]}" == *"--algo td3"* || "${recipe[*]}" == *"--algo ddpg"* ]] && off_policy=1
# One learner worker for the off-policy recipes: their updates of 256 samples gain nothing from a second.
threads="${THREADS:-$((off_policy ? 1 : 2))}"
# The PPO recipes' recorded seeds (results/seeds) were trained on LibTorch's modules, before the
# fused kernels became ppo.kernel's default (2026-12-25): the recipes pin that kernel, so that a
# seed trains to the same bits again. KERNEL=fused trains about 1.4x faster, to other bits.
kernel="${KERNEL:-torch}"
[[ "$kernel" == torch || "$kernel" == fused ]] || { echo "reproduce.sh: KERNEL must be 'torch' or 'fused', not '$kernel'" >&2; exit 2; }
((off_policy)) || recipe+=(--set "ppo.kernel=\"$kernel\"")
# with_steps ARRAY N: the --total-steps of the command line in the array named ARRAY set to N.
with_steps() {
  local -n cmd="$1"
  local i
  for i in "${!cmd[@]}"; do [[ "${cmd[$i]}" == --total-steps ]] && cmd[$((i + 1))]="$2"; done
  return 0
}
if [[ -n "$smoke" ]]; then  # the recipe's own budget replaced
  with_steps recipe "$smoke"
  for k in "${!phase_steps[@]}"; do phase_steps[$k]="$smoke"; done
  echo "== smoke run: $policy with ${recipe[*]}${phases[*]:+, then ${#phases[@]} more phase(s) of $smoke: ${phases[*]}} (not a policy; nothing recorded or shipped)"
fi
# phase_recipe K: the full command line of phase K >= 2 in the array `cmd`: the recipe with the
# changes of phases 2..K and phase K's budget.
phase_recipe() {
  local k="$1" j
  cmd=("${recipe[@]}")
  for ((j = 0; j < k - 1; ++j)); do
    # shellcheck disable=SC2206  # one phase's arguments, split on spaces (no value has one)
    cmd+=(${phases[$j]})
  done
  with_steps cmd "${phase_steps[$((k - 2))]}"
}
for s in "${seeds[@]}"; do
  [[ "$s" =~ ^[0-9]+$ ]] || { echo "reproduce.sh: seed '$s' is not a non-negative integer" >&2; exit 2; }
done
ship="${SHIP:-}"
[[ -z "$ship" || "$ship" == best || "$ship" =~ ^[0-9]+$ ]] || { echo "reproduce.sh: SHIP must be 'best' or a seed, not '$ship'" >&2; exit 2; }
[[ -x "$build/otter_train" && -x "$build/otter_eval" ]] || bash scripts/build.sh >/dev/null

# train_run DIR SEED ARGS...: otter_train ARGS into DIR, unless DIR holds a finished run; an
# interrupted one is resumed. Fails if the run stopped before its budget.
train_run() {
  local dir="$1" s="$2" keep
  shift 2
  if grep -q "reached train.total_steps" "$dir/train.log" 2>/dev/null; then
    echo "== $policy seed $s: already trained ($dir)"
  elif [[ -f "$dir/checkpoints/latest.pt" ]]; then
    # An interrupted run (stopped by a signal, a kill or a reboot): resume continues it bit for
    # bit (tests/rl/test_determinism.cpp), with the run's own config and the same worker count.
    echo "== $policy seed $s: resuming the interrupted run in $dir"
    [[ -f "$dir/train.log" && ! -f "$dir.log" ]] && mv "$dir/train.log" "$dir.log"
    "$build/otter_train" --resume "$dir" --threads "$threads" 2>>"$dir.log"
    mv "$dir.log" "$dir/train.log"
    tail -1 "$dir/train.log"
  else
    [[ -d "$dir" ]] && rm -rf "$dir"  # started but no checkpoint yet: start again from scratch
    mkdir -p "$(dirname "$dir")"
    echo "== $policy seed $s: otter_train $* --seed $s --threads $threads"
    # checkpoint_every=2 only keeps more checkpoints for the learning curve (same training bits);
    # the off-policy learners keep an iter_N.pt every 10 iterations instead (keep_every), their
    # latest.pt, which holds the replay buffer, staying at its default of every 10 too.
    keep=(--set train.checkpoint_every=2)
    ((off_policy)) && keep=(--set train.keep_every=10)
    "$build/otter_train" "$@" --seed "$s" --threads "$threads" --run-dir "$dir" "${keep[@]}" 2>"$dir.log"
    mv "$dir.log" "$dir/train.log"
    tail -1 "$dir/train.log"
  fi
  if ! grep -q "reached train.total_steps" "$dir/train.log"; then
    # otter_train stopped by SIGINT/SIGTERM exits 0 with a checkpoint: not a finished run.
    echo "reproduce.sh: $policy seed $s stopped before its budget; run the same command again to resume it" >&2
    exit 1
  fi
}

for s in "${seeds[@]}"; do
  dir="$out/$policy/seed_$s"
  nphases=$((1 + ${#phases[@]}))
  phase_dirs=("$dir")
  if ((nphases > 1)); then
    phase_dirs=()
    for ((k = 1; k < nphases; ++k)); do phase_dirs+=("$dir.phase$k"); done
    phase_dirs+=("$dir")
    train_run "$dir.phase1" "$s" "${recipe[@]}"
    for ((k = 2; k <= nphases; ++k)); do
      phase_recipe "$k"
      train_run "${phase_dirs[$((k - 1))]}" "$s" "${cmd[@]}" --init-from "${phase_dirs[$((k - 2))]}/checkpoints/latest.pt"
    done
  else
    train_run "$dir" "$s" "${recipe[@]}"
  fi
  ck="$dir/checkpoints/latest.pt"
  for suite in "${suites[@]}" random-fresh validation; do
    ev="$dir/eval/$suite"
    [[ -f "$ev/summary.json" ]] && continue
    case "$suite" in
      random-fresh) args=(--suite random --seed $((1000 + s))) ;;
      validation)   args=(--suite random --episodes 10000 --seed 7) ;;
      *)            args=(--suite "$suite") ;;
    esac
    "$build/otter_eval" --policy "$ck" "${args[@]}" "${eval_args[@]}" --threads 1 --no-plots --no-trajectories --out "$ev" | head -1
  done
  # Time to >= 95 % held-out success: the permanent checkpoints in order (a two-phase recipe's
  # first phase, then its second, counted from the start of the first), each on 1000 random
  # episodes drawn with seed 2 (no suite's), until one reaches it.
  if [[ ! -f "$dir/time_to_95.txt" ]]; then
    reached="not reached"
    wall0=0 step0=0
    shopt -s nullglob  # a short run may have no permanent checkpoint
    for pi in "${!phase_dirs[@]}"; do
      p="${phase_dirs[$pi]}"
      for c in "$p"/checkpoints/iter_*.pt; do
        it=$((10#$(basename "$c" .pt | sed 's/iter_//')))
        ev="$p/curve/iter_$it"
        [[ -f "$ev/summary.json" ]] || "$build/otter_eval" --policy "$c" --suite random --seed 2 "${eval_args[@]}" --threads 1 \
          --no-plots --no-trajectories --out "$ev" >/dev/null
        ok=$(/usr/bin/python3 -c "import json,sys; print(int(json.load(open(sys.argv[1]))['success_rate'] >= 0.95))" "$ev/summary.json")
        if [[ "$ok" == 1 ]]; then
          phase=""
          ((${#phase_dirs[@]} > 1)) && phase=", phase $((pi + 1))"
          reached=$(awk -F, -v it="$it" -v w0="$wall0" -v s0="$step0" -v ph="$phase" \
            'NR > 1 && $1 == it { printf "%.1f s, %d env steps, iteration %d%s", $3 + w0, $2 + s0, it, ph }' "$p/metrics.csv")
          break 2
        fi
      done
      # The next phase counts on from this one's end (its last metrics row).
      read -r wall0 step0 < <(awk -F, -v w0="$wall0" -v s0="$step0" 'NR > 1 { w = $3; s = $2 } END { printf "%.3f %d\n", w + w0, s + s0 }' "$p/metrics.csv")
    done
    echo "$reached" > "$dir/time_to_95.txt"
  fi
  echo "   time to >= 95 % held-out success: $(cat "$dir/time_to_95.txt")"
  if [[ -n "$record" ]]; then /usr/bin/python3 tools/seed_table.py --record "$dir" "$record/$policy/seed_$s"; fi
done
if [[ "$ship" == best ]]; then
  # Over every recorded seed (also those whose run directory is gone, e.g. the shipped one's).
  ship=$(/usr/bin/python3 tools/seed_table.py --best validation "${record:-$out}/$policy")
fi
if [[ -n "$ship" ]]; then
  ck="$out/$policy/seed_$ship/checkpoints/latest.pt"
  # The final iter_N.pt of an off-policy run: latest.pt's policy without its replay buffer.
  ((off_policy)) && ck="$(ls "$out/$policy/seed_$ship"/checkpoints/iter_*.pt 2>/dev/null | tail -1)"
  if [[ -n "$ck" && -f "$ck" ]]; then
    cp "$ck" "models/$policy.pt"
    echo "shipped models/$policy.pt (seed $ship)"
  elif [[ -n "$record" && -f "$record/$policy/seed_$ship/SOURCE" ]] && grep -q "^models/$policy.pt" "$record/$policy/seed_$ship/SOURCE"; then
    echo "models/$policy.pt already is seed $ship ($record/$policy/seed_$ship/SOURCE); kept"
  else
    echo "reproduce.sh: no trained seed $ship in $out/$policy" >&2
    exit 1
  fi
fi
/usr/bin/python3 tools/seed_table.py "${record:-$out}/$policy"
