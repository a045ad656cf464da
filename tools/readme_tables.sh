#!/usr/bin/env bash
# The README's comparison with the thesis: every shipped policy and the scripted line-of-sight
# controller on the suites of its task, deterministic, default seed 1, one thread.
#
#   bash tools/readme_tables.sh [OUT=eval]      (NO_COMMAND=1 leaves out the command column)
#
# Writes OUT/<policy>_<suite>/ (otter_eval outputs, no plots) and prints the Markdown table of
# tools/thesis_table.py. Needs a build (bash scripts/build.sh).
set -euo pipefail
here="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
out="${1:-eval}"
build="${BUILD_DIR:-$here/build}"
suites_of() {
  case "$1" in
    case1) echo "thesis-7.1 random" ;;
    case2) echo "thesis-case2 random" ;;
    case3_dvl | case3_unknown) echo "thesis-7.2 current-grid random" ;;
  esac
}
dirs=()
for p in case1 case2 case3_dvl case3_unknown; do
  for s in $(suites_of "$p"); do
    for who in "$p" "scripted_$p"; do
      d="$out/${who}_$s"
      if [[ "$who" == scripted_* ]]; then policy=(--policy scripted --config "$here/configs/$p.toml"); else policy=(--policy "$here/models/$p.pt"); fi
      [[ -f "$d/summary.json" ]] || "$build/otter_eval" "${policy[@]}" --suite "$s" --seed 1 --threads 1 \
        --no-plots --no-trajectories --out "$d" >/dev/null
      dirs+=("$d")
    done
  done
done
/usr/bin/python3 "$here/tools/thesis_table.py" ${NO_COMMAND:+--no-command} "${dirs[@]}"
