#!/usr/bin/env bash
# Set up (if needed) and start the main job.
set -euo pipefail
cd "$(dirname "$0")/.."
STEWART_DOCK_NO_BROWSER=1 bash scripts/setup.sh
. .venv/bin/activate
exec stewart-dock console "$@"
