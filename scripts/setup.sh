#!/usr/bin/env bash
# Set up a fresh machine for stewart-dock: a project virtualenv with the package and its test
# tools, and Debian's chromium for the real-browser tests. Idempotent; safe to re-run.
set -euo pipefail
cd "$(dirname "$0")/.."

if [ ! -x .venv/bin/python ]; then
    python3 -m venv .venv
fi
. .venv/bin/activate
stamp=.venv/.stewart-dock-installed
if [ ! -f "$stamp" ] || [ pyproject.toml -nt "$stamp" ]; then
    python -m pip install --quiet --upgrade pip
    python -m pip install --quiet -e ".[test]"
    touch "$stamp"
fi

# compile the loop's numba kernels into their cache now (a few seconds once cached): a cold
# first start of the console or a test's loop process would otherwise spend about a minute
python -c "from app.upper.loop import DockingLoop, LoopConfig; DockingLoop(LoopConfig(scenario='docking'))"

if [ "${STEWART_DOCK_NO_BROWSER:-0}" != "1" ] && ! command -v chromium >/dev/null 2>&1; then
    if [ "$(id -u)" = "0" ]; then
        apt-get update -qq
        DEBIAN_FRONTEND=noninteractive apt-get install -y -qq chromium >/dev/null
    else
        echo "chromium is missing: run 'sudo apt-get install -y chromium' for the browser tests" >&2
    fi
fi
