#!/usr/bin/env bash
# Set up (Debian packages), build and run the whole test suite with CTest, then the sanitizer
# suite (scripts/sanitize.sh: the whole suite again under ASan + UBSan, in build-asan). This is
# what CI runs (.ci/run). OTTER_SANITIZE_TESTS=0 stops after the normal suite (about a third of
# the time). OTTER_FUZZ_TESTS=1 adds 30 s of each fuzz target (scripts/fuzz.sh, libFuzzer with
# clang 14, in build-fuzz); not in CI yet: docs/reliability.md, "Fuzzing", says why.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
bash scripts/build.sh
ctest --test-dir "${BUILD_DIR:-build}" --output-on-failure -j"$(nproc)"
if [[ "${OTTER_SANITIZE_TESTS:-1}" != 0 ]]; then
  bash scripts/sanitize.sh
fi
if [[ "${OTTER_FUZZ_TESTS:-0}" == 1 ]]; then
  bash scripts/fuzz.sh --time 30
fi
