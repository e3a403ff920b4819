#!/usr/bin/env bash
# Install ResBench from the project's own files, every version pinned by a lock (scripts/lock.sh).
#
#   bash scripts/install.sh
#       dev (the README's set-up, CI's .ci/run): into ./.venv (created if missing), the package
#       editable with the `test` extra, versions from requirements-test.lock.
#       RESBENCH_NO_VENV=1 installs into the current Python instead; RESBENCH_EXTRAS picks the
#       extras (default `test`; extras not in the lock resolve freely). As root with apt it also
#       installs Debian's chromium for the board's browser test (RESBENCH_NO_BROWSER=1: not).
#
#   bash scripts/install.sh runtime --lock requirements.lock [--only deps|package]
#       the Docker image (docker/Dockerfile) and docker/rootfs_smoke.sh: into the current Python
#       (${PYTHON:-python3}), the runtime only (no test extras), non-editable.
#       --only deps     the locked dependencies only (needs the lock, constraints.txt and this
#                       script; no sources): the image's dependency layer.
#       --only package  the package itself, --no-deps, then `pip check` (the dependencies must be
#                       there): the image's source layer.
#       Without --only, both, in that order.
#
# In both modes torch is installed first, pinned to 2.13.0: a bare `torch` requirement on a
# machine without torch pulls a multi-GB CUDA build. Set TORCH_INDEX_URL to a CPU wheel index
# where the CPU build is not already available locally (pip's find-links); torch is then taken
# from that index alone and its own dependencies from the default index, under the lock.
set -euo pipefail
cd "$(dirname "$0")/.."

usage() { echo "usage: bash scripts/install.sh [runtime --lock FILE [--only deps|package]]" >&2; exit 2; }
MODE=dev LOCK="" ONLY=""
if [ "${1:-}" = runtime ]; then MODE=runtime; shift; fi
while [ $# -gt 0 ]; do
  case "$1" in
    --lock) [ $# -ge 2 ] || usage; LOCK=$2; shift 2 ;;
    --only) [ $# -ge 2 ] || usage; ONLY=$2; shift 2 ;;
    *) usage ;;
  esac
done
case "$ONLY" in ""|deps|package) ;; *) usage ;; esac
[ "$MODE" = runtime ] || [ -z "$ONLY" ] || { echo "install.sh: --only is for the runtime mode" >&2; exit 2; }
if [ -z "$LOCK" ]; then
  [ "$MODE" = runtime ] && LOCK=requirements.lock || LOCK=requirements-test.lock
fi
if [ ! -f "$LOCK" ]; then
  echo "install.sh: lock file $LOCK not found; regenerate the locks with: bash scripts/lock.sh" >&2
  exit 2
fi

PY=${PYTHON:-python3}
if [ "$MODE" = dev ] && [ "${RESBENCH_NO_VENV:-0}" != 1 ]; then
  [ -x .venv/bin/python ] || "$PY" -m venv .venv
  PY=.venv/bin/python
fi
PIN=(-c constraints.txt -c "$LOCK")
pip_install() {
  if ! "$PY" -m pip install --quiet "$@"; then
    echo "install.sh: pip failed under the lock $LOCK. If setup.cfg's requirements or" \
         "constraints.txt changed, regenerate the locks: bash scripts/lock.sh" >&2
    exit 1
  fi
}

install_deps() {
  pip_install "${PIN[@]}" --upgrade pip
  # torch alone first (--no-deps: from a CPU index, only torch itself; its dependencies come
  # with the rest, pinned by the lock).
  pip_install ${TORCH_INDEX_URL:+--index-url "$TORCH_INDEX_URL"} --no-deps "${PIN[@]}" torch==2.13.0
}

install_browser() {
  # The leaderboard's browser test drives Debian's Chromium (playwright cannot download its
  # own browsers here). Best effort: as root with apt, unless RESBENCH_NO_BROWSER=1; without
  # it that test is skipped with the reason.
  command -v chromium >/dev/null && return 0
  [ "${RESBENCH_NO_BROWSER:-0}" != 1 ] || return 0
  if [ "$(id -u)" = 0 ] && command -v apt-get >/dev/null; then
    echo "install.sh: installing Debian's chromium for the board's browser test" >&2
    { apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq \
        --no-install-recommends chromium >/dev/null; } \
      || echo "install.sh: could not install chromium; the browser test will be skipped" >&2
  else
    echo "install.sh: no chromium (install it as root: apt-get install chromium); the" \
         "browser test will be skipped" >&2
  fi
}

if [ "$MODE" = dev ]; then
  install_deps
  pip_install "${PIN[@]}" -e ".[${RESBENCH_EXTRAS:-test}]"
  install_browser
else
  if [ "$ONLY" != package ]; then
    install_deps
    pip_install "${PIN[@]}" -r "$LOCK"
  fi
  if [ "$ONLY" != deps ]; then
    pip_install "${PIN[@]}" --no-deps .
    "$PY" -m pip check
  fi
fi
if [ "$ONLY" != deps ]; then
  "$PY" -c "import resbench, torch; print('resbench installed; torch', torch.__version__)"
fi
