#!/usr/bin/env bash
# Install ResBench and what its tests need, from the project's own files.
# Used by the README's set-up command, by CI (.ci/run) and by the Docker image (docker/Dockerfile).
#
#   bash scripts/install.sh                 # into ./.venv (created if missing)
#   RESBENCH_NO_VENV=1 bash scripts/install.sh   # into the current Python (the Docker image)
#
# torch is installed first, pinned to 2.13.0: a bare `torch` requirement on a machine without
# torch pulls a multi-GB CUDA build. Set TORCH_INDEX_URL to a CPU wheel index where the CPU
# build is not already available locally.
set -euo pipefail
cd "$(dirname "$0")/.."
PY=${PYTHON:-python3}
EXTRAS=${RESBENCH_EXTRAS:-test}
if [ "${RESBENCH_NO_VENV:-0}" != 1 ]; then
  [ -x .venv/bin/python ] || "$PY" -m venv .venv
  PY=.venv/bin/python
fi
"$PY" -m pip install --quiet --upgrade pip
"$PY" -m pip install --quiet ${TORCH_INDEX_URL:+--index-url "$TORCH_INDEX_URL"} torch==2.13.0
"$PY" -m pip install --quiet -c constraints.txt -e ".[${EXTRAS}]"
"$PY" -c "import resbench, torch; print('resbench installed; torch', torch.__version__)"
