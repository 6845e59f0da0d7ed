#!/usr/bin/env bash
# Set up (scripts/setup.sh, with the ray extra) and run the whole test suite.
set -euo pipefail
cd "$(dirname "$0")/.."
ZENAV_EXTRAS=ray ./scripts/setup.sh  # the sweep's Ray executor is tested too
export RERUN_ANALYTICS=0
exec .venv/bin/python -m pytest "$@"
