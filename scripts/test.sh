#!/usr/bin/env bash
# Set up (Debian packages), build and run the whole test suite with CTest.
# With OTTER_SANITIZE_TESTS=1, then also the sanitizer suite (scripts/sanitize.sh: the whole suite
# again under ASan + UBSan, in build-asan) and each fuzz target for 30 s (scripts/fuzz.sh,
# libFuzzer with clang 14, in build-fuzz). CI does not set it yet: docs/reliability.md says why.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
bash scripts/build.sh
ctest --test-dir "${BUILD_DIR:-build}" --output-on-failure -j"$(nproc)"
if [[ "${OTTER_SANITIZE_TESTS:-0}" == 1 ]]; then
  bash scripts/sanitize.sh
  bash scripts/fuzz.sh --time 30
fi
