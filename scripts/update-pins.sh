#!/usr/bin/env bash
# Move the pins to what the registry serves today and refresh the golden recordings with them:
# a fresh .venv-pins gets the newest versions pyproject.toml allows, constraints.txt is rewritten
# from it, .venv is rebuilt from the new pins, and `zenav replay --refresh-golden` re-records the
# goldens (printing how their figures moved). Review both diffs and commit them together.
set -euo pipefail
cd "$(dirname "$0")/.."
PY=${PYTHON:-$(command -v python3.11 || command -v python3)}
rm -rf .venv-pins
"$PY" -m venv .venv-pins
.venv-pins/bin/python -m pip install --quiet --upgrade pip
.venv-pins/bin/python -m pip install --quiet -e ".[ray,test]"  # the extras' pins too
{
  sed -n '1,/^# which refreshes/p' constraints.txt
  .venv-pins/bin/python -m pip freeze --exclude-editable | grep -v '^zenav'
} > constraints.txt.new
mv constraints.txt.new constraints.txt
rm -rf .venv-pins .venv
ZENAV_EXTRAS=ray,test ./scripts/setup.sh
RERUN_ANALYTICS=0 .venv/bin/zenav replay --refresh-golden
git --no-pager diff --stat constraints.txt recordings/golden
