#!/usr/bin/env bash
# The README's test command: install what the tests need on a fresh Debian machine, then run them.
#   system: Node.js and npm (the independent TypeScript MCAP reader), Debian's chromium (the report's and the
#           verify page's browser tests, driven by Playwright, which never downloads a browser of its own);
#   Python: drogue with its [test] extra, in drogue's own environment .venv (scripts/install.sh: a system
#           Python refuses `pip install`), which the tests then run in;
#   npm: the reader's @mcap/core (tests/mcap_ts, from its lock file).
# A tool that cannot be installed stops here with one line saying what to install; no test skips for it.
set -euo pipefail
cd "$(dirname "$0")/.."

missing=()
command -v node >/dev/null 2>&1 || missing+=(nodejs)
command -v npm >/dev/null 2>&1 || missing+=(npm)
[ -x /usr/bin/chromium ] || missing+=(chromium)
if [ ${#missing[@]} -gt 0 ]; then
  if [ "$(id -u)" -eq 0 ]; then
    apt-get update -q && apt-get install -y -q "${missing[@]}"
  elif command -v sudo >/dev/null 2>&1; then
    sudo apt-get update -q && sudo apt-get install -y -q "${missing[@]}"
  else
    echo "tests/run.sh: missing ${missing[*]}: install them (apt-get install ${missing[*]}) and run again" >&2
    exit 1
  fi
fi
[ -x /usr/bin/chromium ] || { echo "tests/run.sh: /usr/bin/chromium is missing after apt-get install chromium" >&2; exit 1; }

bash scripts/install.sh test
npm ci --prefix tests/mcap_ts --no-audit --no-fund
# the tests run the `drogue` and `track` commands too: the environment's, first on PATH
. .venv/bin/activate
# on every core (pytest-xdist; `-n 0` after it runs in one process), the 25 slowest tests listed at the
# end; pytest exits non-zero when it collects no tests, so this cannot pass silently
exec python -m pytest -n auto --durations=25 "$@"
