#!/usr/bin/env bash
# Makes drogue's own environment, .venv at the repository root, and installs drogue into it (editable), with
# the extras named as arguments (`bash scripts/install.sh test`). The README's two commands start with it, so
# that they work on a system Python too (Debian and Ubuntu refuse `pip install` there: externally-managed-environment).
#   Python: the first of $PYTHON, python3, python3.13, python3.12, python3.11 that is 3.11 or newer.
#   venv:   where the Python has no venv module (Debian's python3-venv not installed), it is installed with
#           apt-get when this runs as root or with sudo; otherwise one line says what to install.
# An existing .venv is reused (a second run installs only what changed).
set -euo pipefail
cd "$(dirname "$0")/.."

fail() { echo "scripts/install.sh: $*" >&2; exit 1; }

python=""
for candidate in ${PYTHON:-} python3 python3.13 python3.12 python3.11; do
  if command -v "$candidate" >/dev/null 2>&1 \
     && "$candidate" -c 'import sys; sys.exit(sys.version_info < (3, 11))' 2>/dev/null; then
    python="$candidate"; break
  fi
done
if [ -z "$python" ]; then
  found="$(python3 --version 2>&1 || echo 'no python3')"
  fail "drogue needs Python 3.11 or newer (found: $found); install it (Debian 12: apt-get install python3 python3-venv) or set PYTHON=/path/to/python3.11"
fi

if [ ! -x .venv/bin/python ]; then
  if ! "$python" -m venv .venv >/dev/null 2>&1; then
    rm -rf .venv
    version="$("$python" -c 'import sys; print(f"{sys.version_info[0]}.{sys.version_info[1]}")')"
    packages=(python3-venv "python${version}-venv")
    if [ "$(id -u)" -eq 0 ] && command -v apt-get >/dev/null 2>&1; then
      apt-get update -q && apt-get install -y -q "${packages[@]}"
    elif command -v sudo >/dev/null 2>&1 && command -v apt-get >/dev/null 2>&1; then
      sudo apt-get update -q && sudo apt-get install -y -q "${packages[@]}"
    else
      fail "$python has no working venv module: install ${packages[*]} (Debian/Ubuntu) and run again"
    fi
    "$python" -m venv .venv || fail "$python -m venv .venv failed after installing ${packages[*]}"
  fi
fi

target="."
if [ $# -gt 0 ]; then
  target=".[$(IFS=,; echo "$*")]"
fi
.venv/bin/python -m pip install -q --upgrade pip
.venv/bin/python -m pip install -q -e "$target"
