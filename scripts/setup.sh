#!/usr/bin/env bash
# Set up a fresh Debian/Ubuntu machine for this project: the Debian libraries that
# open3d (libusb) and headless MuJoCo rendering (EGL / OSMesa) load at run time, a
# virtual environment in .venv, and the project with its [sim] and [dev] extras.
# With --browser also Debian's Chromium, which the tablet page's tests drive headless.
# Idempotent: a second run only checks. Run as root or as a user with sudo.
set -euo pipefail
cd "$(dirname "$0")/.."

DEBS=(libusb-1.0-0 libegl1 libegl-mesa0 libgl1-mesa-dri libosmesa6 libgomp1 python3-venv)
if [ "${1:-}" = "--browser" ]; then DEBS+=(chromium fonts-dejavu-core); fi

as_root() {
  if [ "$(id -u)" -eq 0 ]; then "$@"; elif command -v sudo >/dev/null; then sudo "$@"; else
    echo "setup: need root or sudo to install Debian packages: ${DEBS[*]}" >&2; return 1; fi
}

missing=()
for p in "${DEBS[@]}"; do
  dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed" || missing+=("$p")
done
if [ "${#missing[@]}" -gt 0 ]; then
  echo "setup: installing Debian packages: ${missing[*]}" >&2
  as_root apt-get update -qq
  as_root env DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends "${missing[@]}"
fi

PY=${PYTHON:-python3}
if ! "$PY" -c 'import sys; sys.exit(sys.version_info < (3, 11))' 2>/dev/null; then
  echo "setup: need Python >= 3.11 (Debian 12, Ubuntu 24.04 or newer); $PY is" \
       "$("$PY" --version 2>&1). Set PYTHON=/path/to/python3.11 and run again." >&2
  exit 1
fi
if [ ! -x .venv/bin/python ]; then
  echo "setup: creating .venv with $($PY --version)" >&2
  "$PY" -m venv .venv
fi
stamp=.venv/.installed-$(sha1sum pyproject.toml | cut -c1-12)
if [ ! -f "$stamp" ]; then
  echo "setup: installing the project and its dependencies into .venv (first time: a few minutes)" >&2
  .venv/bin/python -m pip install -q --upgrade pip
  .venv/bin/python -m pip install -q -e ".[sim,dev]"
  rm -f .venv/.installed-* && touch "$stamp"
fi
