#!/usr/bin/env bash
# Smoke test of the Docker image's steps where no Docker engine exists: a Debian bookworm root file
# system (debootstrap), the image's files copied in as docker/Dockerfile's COPY lines name them, the
# image's install steps (scripts/install.sh's runtime mode, the same commands as the Dockerfile's
# RUN lines; tests/test_docker.py checks that) and docker/warm_caches.py run in a chroot as an
# unprivileged user, then one `benchmark run`, a check that a default-config run finds every cache
# entry, and (when the CLI has it) a submission and its `benchmark leaderboard verify`, all without
# network (unshare --net, like --network none).
# Each step is timed; a summary is printed at the end, also when a step fails.
#
#   sudo nice bash docker/rootfs_smoke.sh [ROOTFS_DIR]     # default /var/tmp/resbench-rootfs
#
# Needs root (debootstrap, mount, chroot) and the network (Debian mirror, PyPI). Not part of CI.
# Differences from the image, on purpose: Debian's python3 (3.11.2) in a venv owned by the user
# instead of the python:3.11.7 image's interpreter as root (Debian's python is externally managed),
# and torch's CPU wheel from the host's pip find-links folder instead of TORCH_INDEX_URL.
# RESBENCH_SMOKE_REUSE=1 reuses a rootfs left by an earlier run (skips debootstrap and apt);
# RESBENCH_SMOKE_KEEP=1 keeps the rootfs afterwards (it is deleted otherwise).
# RESBENCH_SMOKE_ENV="NAME=value ..." adds variables to the chroot's environment (e.g. the board
# operator's hidden-seed secret for verify); RESBENCH_SMOKE_VERIFY_ARGS adds arguments to verify.
set -euo pipefail
REPO=$(cd "$(dirname "$0")/.." && pwd)
DIR=${1:-/var/tmp/resbench-rootfs}
SUITE=bookworm
UID_=1000
APP=/opt/resbench VENV=/opt/venv CACHE=/opt/resbench-cache WHEELS=/opt/wheels HOST_CA=/opt/host-ca.crt

[ "$(id -u)" = 0 ] || { echo "rootfs_smoke: needs root (debootstrap, mount, chroot)" >&2; exit 2; }
case "$DIR" in /|/usr|/usr/*|/etc|/etc/*|/home|/bin|/lib|/opt|"") echo "rootfs_smoke: refusing DIR=$DIR" >&2; exit 2 ;; esac

STEPS=() CUR="" T0=0 RESULT=""
now_ms() { echo $(( $(date +%s%N) / 1000000 )); }
record() { STEPS+=("$(printf '%-36s %8.1f s  %s' "$CUR" "$(( $(now_ms) - T0 ))e-3" "$1")"); CUR=""; }
# step NAME FUNCTION: run and time it. Under set -e a failure ends the script; the EXIT trap then
# records the failed step.
step() {
  CUR=$1 T0=$(now_ms)
  echo "=== $CUR"
  RESULT=ok
  "$2"
  record "$RESULT"
}

MOUNTS=()
mount_in() {  # mount_in TARGET MOUNT-ARGS...: mount under DIR and remember it for cleanup
  local target=$DIR$1; shift
  mkdir -p "$target"
  mount "$@" "$target"
  MOUNTS+=("$target")
}
remove_rootfs() {  # never through a mount: refuse while anything is mounted under DIR
  [ -e "$DIR" ] || return 0
  if findmnt -rn -o TARGET | grep -q -F "$DIR"; then
    echo "rootfs_smoke: something is still mounted under $DIR; not deleting it" >&2
    return 1
  fi
  rm -rf --one-file-system "$DIR"
}
cleanup() {
  local rc=$? i
  [ -z "$CUR" ] || record "FAILED (exit $rc)"
  for ((i = ${#MOUNTS[@]} - 1; i >= 0; i--)); do
    umount "${MOUNTS[i]}" 2>/dev/null || umount -l "${MOUNTS[i]}" || true
  done
  echo; echo "=== rootfs smoke summary ($DIR)"
  printf '%s\n' "${STEPS[@]}"
  [ "${RESBENCH_SMOKE_KEEP:-0}" = 1 ] || remove_rootfs || true
  echo "rootfs smoke: $([ $rc = 0 ] && echo PASS || echo "FAIL (exit $rc)")"
  exit $rc
}
trap cleanup EXIT

# The host's pip settings that matter here (FACTS: cert = the CA bundle, find-links = torch's CPU wheel).
pip_setting() { pip config list 2>/dev/null | sed -n -E "s/^[^=]*\.$1='(.*)'$/\1/p" | tail -1; }
HOST_CERT=$(pip_setting cert); HOST_CERT=${HOST_CERT:-/etc/ssl/certs/ca-certificates.crt}
HOST_WHEELS=$(pip_setting find-links)
[ -f "$HOST_CERT" ] || { echo "rootfs_smoke: no CA bundle at $HOST_CERT" >&2; exit 2; }
if [ -z "$HOST_WHEELS" ] || ! ls "$HOST_WHEELS"/torch-2.13.0+cpu-*.whl >/dev/null 2>&1; then
  echo "rootfs_smoke: no torch 2.13.0 CPU wheel in the host's pip find-links ('${HOST_WHEELS}');" \
       "without it pip would pull the multi-GB CUDA build" >&2
  exit 2
fi

bootstrap() {
  command -v debootstrap >/dev/null || { apt-get update -qq && apt-get install -y -qq debootstrap; }
  remove_rootfs
  debootstrap --variant=minbase "$SUITE" "$DIR" >"$DIR.debootstrap.log" 2>&1 \
    || { tail -20 "$DIR.debootstrap.log" >&2; return 1; }
  rm -f "$DIR.debootstrap.log"
}

# The image's Debian packages: the Dockerfile's `apt-get install` line.
image_apt_packages() {
  sed -n -E 's/.*apt-get install -y --no-install-recommends (.*)$/\1/p' "$REPO/docker/Dockerfile" \
    | sed -E 's/\\$//; s/&&.*//' | tr -s ' ' '\n' | grep -v '^$'
}

system_packages() {
  cp -L /etc/resolv.conf "$DIR/etc/resolv.conf"
  chroot "$DIR" apt-get update -qq
  # shellcheck disable=SC2046
  DEBIAN_FRONTEND=noninteractive chroot "$DIR" apt-get install -y -qq --no-install-recommends \
    python3 python3-venv $(image_apt_packages) >/dev/null
  # After apt (installing ca-certificates there rewrites the bundle): the host's CA bundle.
  cp -L "$HOST_CERT" "$DIR$HOST_CA"
}

mounts() {
  mount_in /proc -t proc proc
  mount_in /sys -t sysfs -o ro sysfs
  mount_in /dev --bind /dev
  mount_in /dev/shm -t tmpfs -o mode=1777 tmpfs
}

# The unprivileged user, the venv it owns, and the image's files where the Dockerfile puts them.
user_and_files() {
  grep -q '^resbench:' "$DIR/etc/passwd" \
    || echo "resbench:x:$UID_:$UID_:ResBench:/home/resbench:/bin/bash" >> "$DIR/etc/passwd"
  grep -q '^resbench:' "$DIR/etc/group" || echo "resbench:x:$UID_:" >> "$DIR/etc/group"
  rm -rf --one-file-system "${DIR:?}$APP" "${DIR:?}$WHEELS"
  mkdir -p "$DIR/home/resbench" "$DIR$APP" "$DIR$VENV" "$DIR$CACHE" "$DIR/work" "$DIR$WHEELS"
  # torch's CPU wheel (copied, not bind-mounted: nothing of the host's is under DIR when it is removed)
  cp "$HOST_WHEELS"/torch-2.13.0+cpu-*.whl "$DIR$WHEELS/"
  # The Dockerfile's `COPY SRC... DEST/` lines (no flags), DEST relative to its WORKDIR $APP:
  # a folder's contents go into DEST, a file into DEST.
  local line s words dest
  while read -r line; do
    read -r -a words <<<"${line#COPY }"
    dest=$DIR$APP/${words[-1]}; unset 'words[-1]'
    mkdir -p "$dest"
    for s in "${words[@]}"; do
      if [ -d "$REPO/$s" ]; then cp -r "$REPO/$s/." "$dest"; else cp "$REPO/$s" "$dest"; fi
    done
  done < <(grep -E '^COPY ' "$REPO/docker/Dockerfile")
  find "$DIR$APP" -name __pycache__ -prune -exec rm -rf {} +
  chown -R "$UID_:$UID_" "$DIR/home/resbench" "$DIR$APP" "$DIR$VENV" "$DIR$CACHE" "$DIR/work"
}

# as_user [--no-net] CMD: run CMD (bash) in the chroot as the user, with the image's environment.
as_user() {
  local net=()
  if [ "$1" = --no-net ]; then net=(unshare --net); shift; fi
  # RESBENCH_SMOKE_ENV is split into NAME=value words on purpose.
  # shellcheck disable=SC2086
  "${net[@]}" chroot --userspec="$UID_:$UID_" --groups="$UID_" "$DIR" /usr/bin/env -i \
    HOME=/home/resbench USER=resbench LANG=C.UTF-8 PATH="$VENV/bin:/usr/local/bin:/usr/bin:/bin" \
    PIP_CERT="$HOST_CA" PIP_FIND_LINKS="$WHEELS" PIP_NO_CACHE_DIR=1 \
    PIP_DISABLE_PIP_VERSION_CHECK=1 PIP_DEFAULT_TIMEOUT=180 PYTHONDONTWRITEBYTECODE=1 \
    RESBENCH_CACHE="$CACHE" NUMBA_CACHE_DIR="$CACHE/numba" OMP_NUM_THREADS=1 RESBENCH_GIT_COMMIT="$(git -C "$REPO" rev-parse HEAD 2>/dev/null || true)" \
    ${RESBENCH_SMOKE_ENV:-} /bin/bash -euo pipefail -c "$1"
}

install_deps() {
  as_user "[ \"\$(id -u)\" != 0 ] || { echo 'not unprivileged' >&2; exit 1; }
           [ -x $VENV/bin/python ] || python3 -m venv $VENV
           cd $APP && bash scripts/install.sh runtime --lock requirements.lock --only deps"
}
install_package() {
  as_user "cd $APP && bash scripts/install.sh runtime --lock requirements.lock --only package"
}
warm_caches() { as_user "cd $APP && python docker/warm_caches.py"; }
benchmark_run() {
  as_user --no-net "cd /work && benchmark run block-insertion promp --seeds 0 \
    --set task.episode_seconds=2.0 --set protocol.eval_episodes=3 --set protocol.curve_episodes=1 \
    && find runs -name '*.json'"
}
# The image's promise: a run of the default task config reads every cache and writes none.
cache_hit_run() {
  as_user --no-net "find $CACHE -type f | sort > /tmp/cache.before
    cd /work && benchmark run block-insertion promp --seeds 1 --out runs-default \
      --set protocol.eval_episodes=1 --set protocol.curve_episodes=1
    find $CACHE -type f | sort | diff /tmp/cache.before - \
      || { echo 'the run above wrote to the cache: warm_caches.py missed an entry' >&2; exit 1; }
    echo 'default-config run: every cache entry was there (nothing written to $CACHE)'"
}
# A submission needs >= 3 seeds and, to be verified, a policy artifact on the default task config:
# residual SAC with a 1-episode budget (a smoke, not a result), seed 0's checkpoint as the artifact.
HAVE_VERIFY=""
submission() {
  if ! as_user "benchmark leaderboard verify --help >/dev/null 2>&1"; then
    RESULT="skipped: this checkout's CLI has no 'benchmark leaderboard verify' yet"
    echo "$RESULT"
    return 0
  fi
  HAVE_VERIFY=1
  as_user --no-net "cd /work && benchmark run block-insertion residual-variance-gate \
      --train-episodes 1 --seeds 0 1 2 --out runs-sub \
      --set protocol.eval_episodes=3 --set protocol.curve_episodes=1
    rec=\$(find runs-sub -name 'seed0-*.json' -not -path '*/.work/*')
    mkdir -p sub
    benchmark submit \"\$(dirname \"\$rec\")\" --method-name rootfs-smoke --artifact \"\$rec\" \
      --out sub/submission.json
    benchmark leaderboard validate sub/submission.json"
}
leaderboard_verify() {
  if [ -z "$HAVE_VERIFY" ]; then
    RESULT="skipped (no verify command)"
    return 0
  fi
  # The operator's secret: made here, kept outside the submission's folder.
  as_user --no-net "head -c 32 /dev/urandom | base64 > \$HOME/board-secret
    cd /work && benchmark leaderboard verify sub/submission.json --secret-file \$HOME/board-secret \
      --hidden-sets 1 --out sub/verifications.json ${RESBENCH_SMOKE_VERIFY_ARGS:-}"
}

if [ "${RESBENCH_SMOKE_REUSE:-0}" = 1 ] && [ -x "$DIR/usr/bin/python3" ]; then
  echo "reusing the rootfs at $DIR (debootstrap and apt skipped)"
  cp -L "$HOST_CERT" "$DIR$HOST_CA"
else
  step "debootstrap --variant=minbase" bootstrap
  step "apt: python3 + image packages" system_packages
fi
mounts
step "copy the image's files, user" user_and_files
step "install.sh runtime --only deps" install_deps
step "install.sh runtime --only package" install_package
step "warm_caches.py" warm_caches
step "benchmark run (no network)" benchmark_run
step "default-config run: cache hit" cache_hit_run
step "submission: SAC 3 seeds, submit" submission
step "leaderboard verify (no network)" leaderboard_verify
