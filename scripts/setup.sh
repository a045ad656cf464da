#!/usr/bin/env bash
# Installs what otter-dock needs from Debian's packages, only when something is missing.
# Idempotent; run as root on Debian 12 (bookworm). Nothing is downloaded any other way.
set -euo pipefail

PACKAGES=(
  build-essential cmake pkg-config git
  libeigen3-dev libcli11-dev libtomlplusplus-dev nlohmann-json3-dev
  libgtest-dev libbenchmark-dev
  libtorch-dev libopenblas0-openmp   # LibTorch with an optimised BLAS (reference BLAS is ~10x slower)
  libgloo-dev                         # distributed training (otter_train as a rank, c10d Gloo headers)
  python3 python3-matplotlib          # plots written by otter_eval (optional at run time)
  python3-dev pybind11-dev python3-numpy python3-pytest   # the otter_dock Python module and its tests
  python3-torch                       # examples/python/ppo_torch.py (PyTorch, same 1.13 as libtorch-dev)
)

missing=()
for p in "${PACKAGES[@]}"; do
  dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed" || missing+=("$p")
done

if [ ${#missing[@]} -gt 0 ]; then
  echo "setup: installing ${missing[*]}"
  if [ "$(id -u)" -ne 0 ]; then
    echo "setup: missing packages and not root; run as root or install: ${missing[*]}" >&2
    exit 1
  fi
  export DEBIAN_FRONTEND=noninteractive
  apt-get update -qq
  apt-get install -y -qq --no-install-recommends "${missing[@]}"
else
  echo "setup: all packages present"
fi

# LibTorch finds BLAS through the libblas.so.3 alternative; make sure it is OpenBLAS, not the
# reference implementation.
blas=$(readlink -f /usr/lib/x86_64-linux-gnu/libblas.so.3 2>/dev/null || true)
case "$blas" in
  *openblas*) ;;
  *)
    if [ "$(id -u)" -eq 0 ] && [ -e /usr/lib/x86_64-linux-gnu/openblas-openmp/libblas.so.3 ]; then
      update-alternatives --set libblas.so.3-x86_64-linux-gnu /usr/lib/x86_64-linux-gnu/openblas-openmp/libblas.so.3
      update-alternatives --set liblapack.so.3-x86_64-linux-gnu /usr/lib/x86_64-linux-gnu/openblas-openmp/liblapack.so.3 || true
    else
      echo "setup: warning: libblas.so.3 is $blas, not OpenBLAS (training will be slow)" >&2
    fi
    ;;
esac
