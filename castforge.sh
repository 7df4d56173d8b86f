#!/usr/bin/env bash
# castforge set-up, build and entry points. On a fresh Debian 12 machine each command installs the
# packages it needs (idempotent; as root or through sudo), builds in Release, then does its job.
#
#   ./castforge.sh demo    # writes sample results under out/demo/
#   ./castforge.sh test    # runs the whole CTest suite (Vulkan tests on lavapipe included)
#   ./castforge.sh build   # only installs and builds; the binary is build/castforge
set -euo pipefail
cd "$(dirname "$0")"

PACKAGES=(
  build-essential cmake pkg-config
  libvulkan-dev mesa-vulkan-drivers vulkan-tools glslang-tools
  libeigen3-dev libcgal-dev libopenvdb-dev libboost-iostreams-dev libboost-dev libtbb-dev libopencv-dev
  libglfw3-dev libimgui-dev libgtest-dev libgmock-dev libbenchmark-dev
  nlohmann-json3-dev libcli11-dev lib3mf-dev xvfb xauth python3
  libpolyclipping-dev libdxflib-dev python3-ezdxf libsqlite3-dev
  libcpp-httplib-dev libhiredis-dev libssl-dev redis-server
  nginx-light openssl
)
BUILD_DIR=${CASTFORGE_BUILD_DIR:-build}

log() { printf 'castforge.sh: %s\n' "$*" >&2; }

install_packages() {
  local missing=()
  for p in "${PACKAGES[@]}"; do
    dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed" || missing+=("$p")
  done
  if ((${#missing[@]} == 0)); then return; fi
  local sudo=()
  if [[ $(id -u) -ne 0 ]]; then
    command -v sudo >/dev/null || { log "need root or sudo to install: ${missing[*]}"; exit 1; }
    sudo=(sudo)
  fi
  log "installing ${missing[*]}"
  "${sudo[@]}" apt-get update -qq
  DEBIAN_FRONTEND=noninteractive "${sudo[@]}" apt-get install -y -qq --no-install-recommends "${missing[@]}" >/dev/null
  # nginx is here for the TLS-proxy test only, which starts its own on loopback: where systemd started
  # the package's default site (port 80 on every address), stop and disable it.
  if [[ " ${missing[*]} " == *" nginx-light "* ]]; then
    if command -v systemctl >/dev/null && systemctl is-active --quiet nginx 2>/dev/null; then
      log "stopping and disabling the nginx service the package started (the tests run their own on loopback)"
      "${sudo[@]}" systemctl disable --now nginx >/dev/null 2>&1 || true
    elif [[ -s /run/nginx.pid ]]; then
      log "stopping the nginx the package started (the tests run their own on loopback)"
      "${sudo[@]}" /usr/sbin/nginx -s quit >/dev/null 2>&1 || true
    fi
  fi
}

build() {
  install_packages
  cmake -S . -B "$BUILD_DIR" -DCMAKE_BUILD_TYPE=Release >/dev/null
  cmake --build "$BUILD_DIR" -j"$(nproc)"
}

vulkan_env() {
  # vulkaninfo and the loader complain when XDG_RUNTIME_DIR is unset; a private folder silences it.
  if [[ -z ${XDG_RUNTIME_DIR:-} || ! -d ${XDG_RUNTIME_DIR:-} ]]; then
    export XDG_RUNTIME_DIR="$PWD/$BUILD_DIR/xdg"
    mkdir -p -m 700 "$XDG_RUNTIME_DIR"
  fi
}

run_tests() {
  vulkan_env
  "$BUILD_DIR/castforge" devices || true
  if [[ ${CASTFORGE_ALLOW_NO_VULKAN:-0} != 1 ]] && ! "$BUILD_DIR/castforge" devices --json | grep -q '"usable": true'; then
    log "no usable Vulkan device: the Vulkan conformance tests cannot run (CASTFORGE_ALLOW_NO_VULKAN=1 skips them deliberately)"
    exit 1
  fi
  start_test_redis
  ctest --test-dir "$BUILD_DIR" --output-on-failure -j"$(nproc)" --timeout 600
}

# The design server's Redis tests (tests/server) use a private redis-server on a free loopback port,
# without persistence, started here and stopped when this script exits (CASTFORGE_TEST_REDIS).
start_test_redis() {
  command -v redis-server >/dev/null || { log "redis-server is missing: the Redis tests will skip"; return; }
  local port
  port=$(python3 -c 'import socket; s = socket.socket(); s.bind(("127.0.0.1", 0)); print(s.getsockname()[1])')
  local dir="$PWD/$BUILD_DIR/redis-test"
  mkdir -p "$dir"
  redis-server --bind 127.0.0.1 --port "$port" --save "" --appendonly no --dir "$dir" \
    --daemonize yes --pidfile "$dir/redis.pid" --logfile "$dir/redis.log" >/dev/null
  trap 'redis-cli -h 127.0.0.1 -p '"$port"' shutdown nosave >/dev/null 2>&1 || true' EXIT
  for _ in $(seq 50); do redis-cli -h 127.0.0.1 -p "$port" ping >/dev/null 2>&1 && break; sleep 0.1; done
  export CASTFORGE_TEST_REDIS="127.0.0.1:$port"
  log "test redis-server on $CASTFORGE_TEST_REDIS"
}

run_demo() {
  vulkan_env
  local out=out/demo
  mkdir -p "$out"
  local cf="$BUILD_DIR/castforge"
  "$cf" devices --json >"$out/devices.json"
  "$cf" sample forearm -o "$out/forearm.ply"
  "$cf" info "$out/forearm.ply" --json >"$out/forearm-info.json"
  "$cf" trim "$out/forearm.ply" --plane 0,0,20,0,0,1 --plane 0,0,230,0,0,-1 -o "$out/forearm-cast-region.ply"
  "$cf" info "$out/forearm-cast-region.ply"
  for part in lower-leg neck; do "$cf" sample "$part" -o "$out/$part.ply"; done
  # Thermal stage from images: a synthetic 2 x 4-view capture of the forearm, mapped back onto it.
  "$cf" sample forearm -o "$out/forearm.ply" --thermal "$out/forearm-capture"
  "$cf" thermal "$out/forearm-cast-region.ply" --capture "$out/forearm-capture/capture/capture.json" -o "$out/thermal"
  # The whole pipeline on the forearm sample (docs/design-job.md). Safety factor 4: sigma_bar 6.25 MPa,
  # which the 4 mm cast exceeds, so the thickness loop works (docs/structural.md).
  "$cf" design --sample forearm --safety-factor 4 -o "$out/cast"
  # Pictures of the result without a display (docs/viewer.md); `castforge view out/demo/cast` opens the window.
  "$cf" view "$out/cast" --field C --screenshot "$out/cast/C.png"
  "$cf" view "$out/cast" --field stress --view iso --screenshot "$out/cast/stress.png"
  log "demo results are in $PWD/$out"
}

case "${1:-}" in
  build) build ;;
  test) build && run_tests ;;
  demo) build && run_demo ;;
  *)
    echo "usage: $0 demo|test|build" >&2
    exit 2
    ;;
esac
