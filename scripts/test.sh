#!/usr/bin/env bash
# Set up (scripts/setup.sh) and run the whole test suite.
set -euo pipefail
cd "$(dirname "$0")/.."
./scripts/setup.sh
export RERUN_ANALYTICS=0
exec .venv/bin/python -m pytest "$@"
