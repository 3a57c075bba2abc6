#!/usr/bin/env bash
# Create the project's environment (.venv) from environment/requirements-lock.txt, if missing.
# Also installs the one system library Open3D and torch need (libusb-1.0-0) when absent.
set -euo pipefail
cd "$(dirname "$0")/.."
VENV=${VENV:-.venv}
PYTHON=${PYTHON:-python3.11}
command -v "$PYTHON" >/dev/null || PYTHON=python3

if ! ldconfig -p 2>/dev/null | grep -q 'libusb-1.0.so.0'; then
  echo "setup: installing the system library libusb-1.0-0 (needed by open3d and torch)"
  if [ "$(id -u)" = 0 ]; then SUDO=""; else SUDO="sudo"; fi
  if command -v apt-get >/dev/null; then
    $SUDO apt-get update -qq && DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq libusb-1.0-0 >/dev/null
  else
    echo "setup: no apt-get here; install libusb-1.0 with your system's package manager" >&2
    exit 1
  fi
fi

stamp="$VENV/.spl-installed"
if [ -f "$stamp" ] && [ "$stamp" -nt environment/requirements-lock.txt ] && [ "$stamp" -nt pyproject.toml ]; then
  exit 0
fi
echo "setup: creating $VENV from environment/requirements-lock.txt"
[ -x "$VENV/bin/python" ] || "$PYTHON" -m venv "$VENV"
"$VENV/bin/python" -m pip install --quiet --disable-pip-version-check -r environment/requirements-lock.txt
"$VENV/bin/python" -m pip install --quiet --disable-pip-version-check --no-deps --no-build-isolation -e .
"$VENV/bin/python" -c "import spl, open3d, torch" >/dev/null  # spl first: SPL_PORTABLE=1 caps NumPy before it loads
touch "$stamp"
echo "setup: done ($("$VENV/bin/python" --version), torch $("$VENV/bin/python" -c 'import torch; print(torch.__version__)'))"
