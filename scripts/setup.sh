#!/usr/bin/env bash
# One-command setup: system packages (only when missing), then a .venv with the project and its dev extras.
set -euo pipefail
cd "$(dirname "$0")/.."

PY=${PYTHON:-python3}
need_apt=()
"$PY" -c "import ensurepip" >/dev/null 2>&1 || need_apt+=(python3-venv)  # Debian ships venv's pip apart
[ -e /usr/lib/x86_64-linux-gnu/libusb-1.0.so.0 ] || ls /usr/lib/*/libusb-1.0.so.0 >/dev/null 2>&1 || need_apt+=(libusb-1.0-0)
ls /usr/lib/*/libGL.so.1 >/dev/null 2>&1 || need_apt+=(libgl1)
ls /usr/lib/*/libEGL.so.1 >/dev/null 2>&1 || need_apt+=(libegl1)
ls /usr/lib/*/libgomp.so.1 >/dev/null 2>&1 || need_apt+=(libgomp1)
[ -x /usr/bin/chromium ] || need_apt+=(chromium)
if [ ${#need_apt[@]} -gt 0 ]; then
  if [ "$(id -u)" = 0 ]; then SUDO=""; else SUDO="sudo"; fi
  echo "setup: installing system packages: ${need_apt[*]}"
  $SUDO apt-get update -qq
  DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq --no-install-recommends "${need_apt[@]}"
fi

# A venv whose creation failed halfway (no ensurepip then) has a python but no pip: make it again.
if [ -x .venv/bin/python ] && ! .venv/bin/python -m pip --version >/dev/null 2>&1; then
  echo "setup: .venv has no pip (an earlier setup failed): making it again"
  rm -rf .venv
fi
if [ ! -x .venv/bin/python ]; then
  "$PY" -m venv .venv
fi
# Reinstall when the dependencies or the set of packages change (an editable install maps the packages it found).
stamp=.venv/.tigrasp-installed
want=$( (cat pyproject.toml; ls -d */__init__.py) | sha256sum | cut -d' ' -f1)
if [ "$(cat "$stamp" 2>/dev/null)" != "$want" ]; then
  .venv/bin/python -m pip install -q --upgrade pip
  .venv/bin/python -m pip install -q -e ".[dev]"
  echo "$want" > "$stamp"
fi
