#!/usr/bin/env bash
# Installs what building and testing vnav needs on a fresh Debian machine
# (run as root). Idempotent: does nothing when everything is there.
set -euo pipefail
cd "$(dirname "$0")/.."

packages=(
  pkg-config clang libclang-dev lld   # bindgen for iceoryx2/opencv, fast linking
  libopencv-dev                       # OpenCV 4.6 (imgproc, features2d, calib3d, videoio, ...)
  iproute2 iptables                   # ip netns, tc, packet loss for the link tests
  python3-venv                        # pymavlink for the autopilot tests
  openssl                             # deploy/certs/make-certs.sh (the secured link)
  chromium                            # the ground station's browser test (headless)
)
# Node.js for the browser test's driver (playwright-core); the machine usually has its own.
command -v node >/dev/null || packages+=(nodejs npm)
missing=()
for p in "${packages[@]}"; do
  dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed" || missing+=("$p")
done
if [ ${#missing[@]} -gt 0 ]; then
  echo "setup: installing ${missing[*]}"
  export DEBIAN_FRONTEND=noninteractive
  apt-get update -qq
  apt-get install -y -qq --no-install-recommends "${missing[@]}" >/dev/null
fi
if ! command -v cargo >/dev/null; then
  echo "setup: cargo (Rust ≥ 1.89) is required and not on PATH" >&2
  exit 1
fi
# The browser test's driver, from tests/browser/package-lock.json (once; `npm ci` again
# only when the lock file changed).
if [ ! -f tests/browser/node_modules/.package-lock.json ] || [ tests/browser/package-lock.json -nt tests/browser/node_modules/.package-lock.json ]; then
  echo "setup: npm ci in tests/browser"
  (cd tests/browser && npm ci --no-audit --no-fund --loglevel=error)
fi
echo "setup: ok"
