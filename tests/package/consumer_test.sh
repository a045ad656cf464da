#!/usr/bin/env bash
# ctest package.cpp_consumer: install this build into a scratch prefix, configure and build
# examples/cpp_consumer against the installed OtterDock package alone, and run it.
#   consumer_test.sh BUILD_DIR SOURCE_DIR
set -euo pipefail
build=$1
src=$2
work=$(mktemp -d "${TMPDIR:-/tmp}/otter_consumer.XXXXXX")
trap 'rm -rf "$work"' EXIT
cmake --install "$build" --prefix "$work/prefix" > "$work/install.log"
test -f "$work/prefix/lib/cmake/OtterDock/OtterDockConfig.cmake"
test -f "$work/prefix/include/otter/docking_env.hpp"
test -f "$work/prefix/share/otter-dock/configs/case3_dvl.toml"
test -f "$work/prefix/include/otter_policy/otter_policy.h"
# A copy of the example, so nothing from the source tree but the example itself is visible.
cp -r "$src/examples/cpp_consumer" "$work/consumer"
cmake -S "$work/consumer" -B "$work/consumer/build" -DCMAKE_BUILD_TYPE=Release \
      -DCMAKE_PREFIX_PATH="$work/prefix" > "$work/configure.log"
cmake --build "$work/consumer/build" -j2 > "$work/build.log"
"$work/consumer/build/random_rollout"
"$work/consumer/build/random_rollout" "$work/prefix/share/otter-dock/configs/case2.toml"
# The exported-policy library alone, on the build-time export of models/case3_dvl.pt if there is one.
if [ -f "$build/generated/policy/case3_dvl.bin" ]; then
  "$work/consumer/build/policy_tick" "$build/generated/policy/case3_dvl.bin"
fi
