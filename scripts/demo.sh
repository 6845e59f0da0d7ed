#!/usr/bin/env bash
# Set up (scripts/setup.sh) and run the default scenario end to end; extra flags go to `zenav run`.
set -euo pipefail
cd "$(dirname "$0")/.."
./scripts/setup.sh
export RERUN_ANALYTICS=0
exec .venv/bin/zenav run "$@"
