#!/usr/bin/env bash
# Set up (scripts/setup.sh, with the ray extra) and run the whole test suite.
set -euo pipefail
cd "$(dirname "$0")/.."
ZENAV_EXTRAS=ray,test ./scripts/setup.sh  # the sweep's Ray executor and the ROS 2 peer are tested too
# `zenav render`'s test drives headless Chromium: Debian's package where none is installed
if ! command -v chromium >/dev/null; then
  (apt-get install -y -qq chromium || (apt-get update -qq && apt-get install -y -qq chromium)) >/dev/null 2>&1 ||
    echo "test.sh: could not install Debian's chromium; the render test will fail" >&2
fi
export RERUN_ANALYTICS=0
exec .venv/bin/python -m pytest "$@"
