#!/usr/bin/env bash
# Create .venv with zenav and its dependencies at the versions pinned in constraints.txt
# (Python >= 3.11 on PATH as python3.11 or python3). ZENAV_EXTRAS=ray also installs the optional
# extras named (comma-separated), e.g. Ray for `zenav sweep --ray`; scripts/test.sh sets it.
set -euo pipefail
cd "$(dirname "$0")/.."
PY=${PYTHON:-$(command -v python3.11 || command -v python3)}
"$PY" -c 'import sys; assert sys.version_info >= (3, 11), "zenav needs Python >= 3.11"'
[ -x .venv/bin/python ] || "$PY" -m venv .venv
.venv/bin/python -m pip install --quiet --upgrade pip
.venv/bin/python -m pip install --quiet -c constraints.txt -e ".${ZENAV_EXTRAS:+[$ZENAV_EXTRAS]}"
