#!/usr/bin/env bash
# Build the whole test suite with AddressSanitizer + UndefinedBehaviorSanitizer and run it (CTest).
#
#   bash scripts/sanitize.sh [--build-only] [--sanitizers LIST] [-R REGEX] [-j N]
#
# Builds into $SAN_DIR (default build-asan) with -DOTTER_SANITIZE=address,undefined (or LIST),
# optimised lightly for speed (-O1 -g1, assertions on), without the Python module (its tests
# would load an instrumented library into an uninstrumented python3), then runs every ctest
# there (or those matching -R REGEX). Any sanitizer report fails its test:
#   UBSAN_OPTIONS=halt_on_error=1:print_stacktrace=1 (and -fno-sanitize-recover in the build),
#   ASAN_OPTIONS=detect_leaks=1:..., LSAN_OPTIONS=suppressions=tests/sanitizer/lsan.supp: leaks are
#   findings except LibTorch's, libgomp's and CPython's own allocations kept until exit (that file
#   names only those libraries, never our code).
# Environment: SAN_DIR, CXX (default g++), SAN_JOBS (default nproc).
set -euo pipefail
cd "$(dirname "$0")/.."
usage() { sed -n '2,14p' "$0" | sed 's/^# \{0,1\}//'; }
build_only=0 sanitizers=address,undefined regex="" jobs="${SAN_JOBS:-$(nproc)}"
while [[ $# -gt 0 ]]; do
  case "$1" in
    -h|--help) usage; exit 0 ;;
    --build-only) build_only=1; shift ;;
    --sanitizers) [[ $# -ge 2 ]] || { echo "sanitize.sh: --sanitizers needs a list" >&2; exit 2; }
                  sanitizers="$2"; shift 2 ;;
    -R) [[ $# -ge 2 ]] || { echo "sanitize.sh: -R needs a regular expression" >&2; exit 2; }
        regex="$2"; shift 2 ;;
    -j) [[ $# -ge 2 && "$2" =~ ^[0-9]+$ && "$2" -gt 0 ]] || { echo "sanitize.sh: -j needs a positive number" >&2; exit 2; }
        jobs="$2"; shift 2 ;;
    *) echo "sanitize.sh: unknown argument '$1' (see --help)" >&2; exit 2 ;;
  esac
done
bash scripts/setup.sh >/dev/null

dir="${SAN_DIR:-build-asan}"
mkdir -p "$dir"
start=$(date +%s)
CXX="${CXX:-g++}" cmake -S . -B "$dir" -DCMAKE_BUILD_TYPE=RelWithDebInfo \
  -DCMAKE_CXX_FLAGS_RELWITHDEBINFO="-O1 -g1" -DOTTER_SANITIZE="$sanitizers" \
  -DOTTER_PYTHON=OFF -DOTTER_BUILD_BENCH=OFF >"$dir/sanitize.configure.log" 2>&1 || {
  cat "$dir/sanitize.configure.log" >&2; exit 1; }
cmake --build "$dir" -j"$jobs" >"$dir/sanitize.build.log" 2>&1 || { tail -40 "$dir/sanitize.build.log" >&2; echo "sanitize.sh: build failed (log $dir/sanitize.build.log)" >&2; exit 1; }
built=$(date +%s)
echo "sanitize.sh: built $dir ($sanitizers) in $((built - start)) s"
[[ $build_only -eq 1 ]] && exit 0

export UBSAN_OPTIONS=halt_on_error=1:print_stacktrace=1
export ASAN_OPTIONS=detect_leaks=1:abort_on_error=1:strict_string_checks=1:check_initialization_order=1
export LSAN_OPTIONS="suppressions=$PWD/tests/sanitizer/lsan.supp:print_suppressions=0"
args=(--test-dir "$dir" --output-on-failure -j"$jobs")
[[ -n "$regex" ]] && args+=(-R "$regex")
status=0
ctest "${args[@]}" || status=$?
echo "sanitize.sh: tests in $(( $(date +%s) - built )) s (build $((built - start)) s)"
exit $status
