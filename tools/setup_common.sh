#!/usr/bin/env bash
# Shared set-up for run.sh and test.sh: install the Debian packages the project uses (only the
# missing ones), then configure and build into build/. Idempotent and quick when nothing changed.
set -euo pipefail

HASEL_PACKAGES=(
  build-essential cmake pkg-config git
  cyclonedds-dev cyclonedds-tools      # DDS C API, idlc, ddsperf
  libsundials-dev                      # CVODE / CVODES
  libeigen3-dev nlohmann-json3-dev libcli11-dev
  libceres-dev                         # least squares (identification)
  libgtest-dev libgmock-dev libbenchmark-dev
  libsqlite3-dev sqlite3               # recordings
  gnuplot-nox fonts-dejavu-core        # figures (pngcairo + svg terminals; the font they use)
  libpng-dev                           # common/plot reads PNGs back (figure checks)
  libcpp-httplib-dev                   # hasel dashboard: HTTP + Server-Sent Events on 127.0.0.1
  libzstd-dev liblz4-dev               # hasel export --format mcap: compressed chunks
  libwebsocketpp-dev libasio-dev       # hasel foxglove: Foxglove WebSocket protocol server
  iproute2                             # network-namespace test
)
# Test-only: validates the generated compose files without a Docker engine (tests/deploy).
# Left out of the service image (deploy/docker/Dockerfile sets HASEL_IMAGE=1).
# chromium: the dashboard's browser test (tests/observe, headless, driven by playwright-core).
# clang-format: the format_check test (tools/format.sh --check).
if [ -z "${HASEL_IMAGE:-}" ]; then
  HASEL_PACKAGES+=(docker-compose chromium clang-format)
fi

hasel_install_packages() {
  local missing=()
  for p in "${HASEL_PACKAGES[@]}"; do
    if ! dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed"; then
      missing+=("$p")
    fi
  done
  if [ ${#missing[@]} -gt 0 ]; then
    echo "[setup] installing: ${missing[*]}"
    if [ "$(id -u)" -ne 0 ]; then
      echo "[setup] error: missing packages and not root; run as root or install: ${missing[*]}" >&2
      exit 1
    fi
    export DEBIAN_FRONTEND=noninteractive
    apt-get update -qq
    apt-get install -y -qq --no-install-recommends "${missing[@]}"
  fi
}

# hasel_build [cmake -D options...]: configures build/ (RelWithDebInfo) when new, or applies the
# given options to it, then builds everything.
hasel_build() {
  local jobs
  jobs=$(nproc 2>/dev/null || echo 2)
  if [ ! -f build/CMakeCache.txt ]; then
    cmake -S . -B build -DCMAKE_BUILD_TYPE=RelWithDebInfo "$@"
  elif [ $# -gt 0 ]; then
    cmake -S . -B build "$@"
  fi
  cmake --build build -j "$jobs"
}
