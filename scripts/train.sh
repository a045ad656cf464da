#!/usr/bin/env bash
# Set up (Debian packages), build, and run the main job: otter_train with the built-in defaults
# (case 3 with measured current, 4096 envs). Extra arguments go to otter_train.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
bash scripts/build.sh
exec "${BUILD_DIR:-build}/otter_train" --envs 4096 "$@"
