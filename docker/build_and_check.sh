#!/usr/bin/env bash
# shellcheck disable=SC2317  # 0.9 reads the functions inside the { } block as unreachable
# Build docker/Dockerfile for real with podman, run it as the image's user with no network, and
# check that its records equal the host's, episode by episode.
#
#   sudo nice -n 5 bash docker/build_and_check.sh            # KEEP=1: keep the image and work dir
#
# Needs: root; podman, runc and debootstrap (apt-get install podman runc debootstrap); the network
# during the build (Debian's mirror, PyPI; no image registry: the base image is made here); the
# torch 2.13.0 CPU wheel in the host's pip find-links folder (`pip config list`; a plain torch
# from PyPI is the multi-GB CUDA build); the host's venv (.venv, scripts/install.sh) for the host
# side of the comparison. Not part of CI (tens of minutes; the README says how long it took).
#
# Steps, each timed (a table at the end, and results/docker/build_and_check.json):
#  1. a bookworm base image: debootstrap --variant=minbase, python3 + python3-venv, a venv at
#     /opt/venv first on PATH (the python:3.11.7-slim image's role: `python`/`pip` on PATH), tar,
#     `podman import`;
#  2. `podman build --from` that base (no registry), the source being `git archive HEAD` (the
#     commit the records name, none of the working tree's uncommitted edits), torch's CPU wheel and
#     the host's CA bundle mounted with --volume and named by the PIP_FIND_LINKS / PIP_CERT
#     build arguments; the image's size from `podman image inspect`;
#  3. in the image, as uid 1000, --network none: `benchmark run` of one cell per engine
#     (block-insertion promp, EPISODES evaluation episodes), and `podman diff` to check that the
#     run changed nothing in the image's cache (every entry it reads was built at build time);
#  4. `benchmark leaderboard verify` of a committed submission (VERIFY_SUBMISSION) and of one made
#     in the image (residual SAC, 1 training episode, 3 seeds: a smoke, not a result) with a secret
#     made here; its exit status is reported, not judged (0 verified, 1 not verified, 2 refused);
#  5. the same cells (and the submission's, SUB_CELL) on the host, from the same commit (installed from the archive into a folder
#     put ahead of the host venv's editable checkout) with a cache of their own, and
#     docker/compare_records.py on the two sets of records.
# Everything made (containers, images, the podman storage, the rootfs, the work dir) lives under
# WORK and is removed at the end unless KEEP=1. podman reads a private containers.conf (runc,
# ulimits: ../shared/FACTS.md) and storage.conf through CONTAINERS_CONF / CONTAINERS_STORAGE_CONF;
# nothing under /etc/containers is changed. With KEEP=1 a second run reuses the base image and
# podman's layer cache (REBUILD_BASE=1 remakes the base).
#
# Settings (environment): WORK (default /var/tmp/resbench-image-check), KEEP, EPISODES (10),
# BACKENDS ("pybullet sapien"), VERIFY_SUBMISSION (default
# results/leaderboard/submissions/rvg-pybullet/submission.json), HOST_PYTHON (default .venv/bin/python),
# SMOKE_SUBMISSION=0 skips the submission made in the image, RESULT (the JSON summary's path).
# Exit 0 when the image built, every step ran and the records agree; 1 otherwise.
# The whole script is one { ... } block, read before any of it runs: editing the file while it
# runs (a build takes minutes) cannot change what this run does.
{
set -euo pipefail
REPO=$(cd "$(dirname "$0")/.." && pwd)
WORK=${WORK:-/var/tmp/resbench-image-check}
KEEP=${KEEP:-0}
EPISODES=${EPISODES:-10}
BACKENDS=${BACKENDS:-pybullet sapien}
VERIFY_SUBMISSION=${VERIFY_SUBMISSION:-results/leaderboard/submissions/rvg-pybullet/submission.json}
HOST_PYTHON=${HOST_PYTHON:-$REPO/.venv/bin/python}
SMOKE_SUBMISSION=${SMOKE_SUBMISSION:-1}
RESULT=${RESULT:-$REPO/results/docker/build_and_check.json}
BASE=localhost/resbench-base:bookworm
IMAGE=localhost/resbench:check
TASK=block-insertion METHOD=promp
CELL_ARGS=(--seeds 0 --set "protocol.eval_episodes=$EPISODES" --set protocol.curve_episodes=1)
# The submission's cell (a learner: its records are compared too, training included).
SUB_CELL=(block-insertion residual-variance-gate --train-episodes 1 --seeds 0 1 2
          --set protocol.eval_episodes=3 --set protocol.curve_episodes=1)

die() { echo "build_and_check: $*" >&2; exit 2; }
# -- what it needs ---------------------------------------------------------------------------------
[ "$(id -u)" = 0 ] || die "needs root (debootstrap, chroot, podman's storage)"
missing=()
for c in podman runc debootstrap git tar; do command -v "$c" >/dev/null || missing+=("$c"); done
[ ${#missing[@]} = 0 ] || die "missing ${missing[*]}: apt-get install podman runc debootstrap"
[ -x "$HOST_PYTHON" ] || die "no host Python at $HOST_PYTHON (bash scripts/install.sh makes .venv)"
case "$WORK" in /|/usr|/usr/*|/etc|/etc/*|/home|/bin|/lib|/opt|/var|/tmp|"") die "refusing WORK=$WORK" ;; esac
pip_setting() { "$HOST_PYTHON" -m pip config list 2>/dev/null | sed -n -E "s/^[^=]*\.$1='(.*)'$/\1/p" | tail -1; }
HOST_CERT=${PIP_CERT:-$(pip_setting cert)}; HOST_CERT=${HOST_CERT:-/etc/ssl/certs/ca-certificates.crt}
HOST_WHEELS=${PIP_FIND_LINKS:-$(pip_setting find-links)}
[ -f "$HOST_CERT" ] || die "no CA bundle at $HOST_CERT"
if [ -z "$HOST_WHEELS" ] || ! ls "$HOST_WHEELS"/torch-2.13.0+cpu-*.whl >/dev/null 2>&1; then
  die "no torch 2.13.0 CPU wheel in the host's pip find-links ('$HOST_WHEELS'); without it pip" \
      "would pull the multi-GB CUDA build"
fi
[ -f "$REPO/$VERIFY_SUBMISSION" ] || die "no submission at $VERIFY_SUBMISSION"
COMMIT=$(git -C "$REPO" rev-parse HEAD)
if ! git -C "$REPO" diff --quiet HEAD -- benchmark core tasks baselines leaderboard docker \
    scripts setup.cfg requirements.lock constraints.txt 2>/dev/null; then
  echo "build_and_check: the working tree has uncommitted changes; the image and the host's" \
       "runs use the commit $COMMIT (git archive), not them" >&2
fi

# -- podman, privately -----------------------------------------------------------------------------
mkdir -p "$WORK"/{logs,out}
export CONTAINERS_CONF=$WORK/containers.conf CONTAINERS_STORAGE_CONF=$WORK/storage.conf
cat >"$CONTAINERS_CONF" <<'EOF'
# build_and_check.sh: crun fails here ("cgroups in hybrid mode not supported") and neither
# runtime may raise the open-files and process limits (../shared/FACTS.md).
[containers]
default_ulimits = ["nofile=1024:1024", "nproc=1024:1024"]
[engine]
runtime = "runc"
EOF
cat >"$CONTAINERS_STORAGE_CONF" <<EOF
[storage]
driver = "overlay"
graphroot = "$WORK/storage"
runroot = "$WORK/storage-run"
EOF

# -- steps, timed ----------------------------------------------------------------------------------
STEPS="$WORK/logs/steps.tsv"; : >"$STEPS"
CUR="" T0=0 RESULT_NOTE="" FAILED=0
now_ms() { echo $(( $(date +%s%N) / 1000000 )); }
record() { printf '%s\t%s\t%s\n' "$CUR" "$(( $(now_ms) - T0 ))" "$1" >>"$STEPS"; CUR=""; }
# step NAME FUNCTION: run and time it; its output goes to the console and logs/NAME.log. A failed
# step is recorded and ends the script (the EXIT trap summarises and cleans up).
step() {
  CUR=$1 T0=$(now_ms) RESULT_NOTE=ok
  echo "=== $CUR"
  # (not a pipe: the function runs in this shell, so its RESULT_NOTE and FAILED count)
  "$2" > >(tee "$WORK/logs/$CUR.log") 2>&1
  record "$RESULT_NOTE"
}

# ct NAME PODMAN-RUN-ARGS...: run the image as uid 1000 with no network, then list what the run
# changed in the image's cache (`podman diff`; logs/cache-NAME.diff) and remove the container.
# A run of a default task config must change nothing there: every cache it reads (assets,
# demonstrations, the compiled kernels) was built at build time. (Not --read-only: numba refuses
# to load its cache from a folder it cannot write, "no locator available".)
CACHE_DIR=/opt/resbench-cache
ct() {
  local name=resbench-check-$1 rc=0; shift
  podman rm -f "$name" >/dev/null 2>&1 || true
  podman run --name "$name" --network none --user 1000:1000 "$@" || rc=$?
  podman diff "$name" | { grep -E "^[ACD] $CACHE_DIR(/|$)" || true; } >"$WORK/logs/cache-$name.diff"
  podman rm -f "$name" >/dev/null
  if [ -s "$WORK/logs/cache-$name.diff" ]; then
    echo "the run changed $(wc -l <"$WORK/logs/cache-$name.diff") entries of the image's cache" \
         "(logs/cache-$name.diff):"; head -5 "$WORK/logs/cache-$name.diff"
  else
    echo "(nothing changed under $CACHE_DIR: every cache entry was in the image)"
  fi
  return "$rc"
}
# A cell run's record is only half the check: it must also have found every cache entry.
cache_untouched() { ! cat "$WORK"/logs/cache-resbench-check-run-*.diff 2>/dev/null | grep -q .; }

make_base() {
  if [ "${REBUILD_BASE:-0}" != 1 ] && podman image exists "$BASE"; then
    RESULT_NOTE="reused $BASE"; echo "$RESULT_NOTE"; return 0
  fi
  local root=$WORK/rootfs
  rm -rf --one-file-system "$root"
  debootstrap --variant=minbase bookworm "$root" >"$WORK/logs/debootstrap.out" 2>&1 \
    || { tail -20 "$WORK/logs/debootstrap.out"; return 1; }
  cp -L /etc/resolv.conf "$root/etc/resolv.conf"
  chroot "$root" apt-get update -qq
  DEBIAN_FRONTEND=noninteractive chroot "$root" apt-get install -y -qq --no-install-recommends \
    python3 python3-venv >/dev/null
  chroot "$root" python3 -m venv /opt/venv
  chroot "$root" apt-get clean
  rm -rf "$root"/var/lib/apt/lists/* "$root/etc/resolv.conf"
  tar -C "$root" --numeric-owner -cf "$WORK/rootfs.tar" .
  rm -rf --one-file-system "$root"
  podman import \
    --change 'ENV PATH=/opt/venv/bin:/usr/local/sbin:/usr/local/bin:/usr/sbin:/usr/bin:/sbin:/bin' \
    --change 'ENV LANG=C.UTF-8' --change 'CMD ["python"]' \
    "$WORK/rootfs.tar" "$BASE"
  rm -f "$WORK/rootfs.tar"
  podman run --rm --network none "$BASE" python -c 'import sys, venv; print("base:", sys.version)'
}

source_tree() {
  rm -rf "$WORK/src"; mkdir -p "$WORK/src"
  git -C "$REPO" archive "$COMMIT" | tar -x -C "$WORK/src"
  echo "source: $COMMIT ($(du -sh "$WORK/src" | cut -f1))"
}

build_image() {
  mkdir -p "$WORK/ca" && cp -L "$HOST_CERT" "$WORK/ca/ca.crt"
  podman build --from "$BASE" --network host --layers \
    --volume "$HOST_WHEELS:/opt/host-wheels:ro" --volume "$WORK/ca:/opt/host-ca:ro" \
    --build-arg TORCH_INDEX_URL= --build-arg PIP_FIND_LINKS=/opt/host-wheels \
    --build-arg PIP_CERT=/opt/host-ca/ca.crt --build-arg "RESBENCH_GIT_COMMIT=$COMMIT" \
    -f "$WORK/src/docker/Dockerfile" -t "$IMAGE" "$WORK/src" 2>&1 | build_step_times
}
# Passes podman build's output through and writes out/build_steps.tsv: each Dockerfile STEP
# (or the final commit) and its seconds, from the times its lines were read.
build_step_times() {
  local line t last="" t0
  t0=$(date +%s)
  : >"$WORK/out/build_steps.tsv"
  while IFS= read -r line; do
    printf '%s\n' "$line"
    case $line in
      "STEP "*|"COMMIT "*)
        t=$(date +%s)
        [ -z "$last" ] || printf '%s\t%s\n' "$last" "$((t - t0))" >>"$WORK/out/build_steps.tsv"
        last=${line:0:100} t0=$t ;;
    esac
  done
  [ -z "$last" ] || printf '%s\t%s\n' "$last" "$(( $(date +%s) - t0 ))" >>"$WORK/out/build_steps.tsv"
}

image_size() {
  podman image inspect --format '{{.Size}}' "$IMAGE" >"$WORK/out/image_size"
  echo "image $IMAGE: $(( $(cat "$WORK/out/image_size") / 1000000 )) MB"
  ct list "$IMAGE" list
}

run_cells() {  # run_cells WHERE OUT-DIR: the cells on every backend, in the image or on the host
  local where=$1 out=$2 b
  rm -rf "$out"; mkdir -p "$out"
  for b in $BACKENDS; do
    echo "--- $TASK $METHOD on $b ($where)"
    if [ "$where" = image ]; then
      chown 1000:1000 "$out"
      ct "run-$b" -v "$out:/work/runs" "$IMAGE" run "$TASK" "$METHOD" --backend "$b" "${CELL_ARGS[@]}"
    else
      (cd "$WORK" && host_benchmark run "$TASK" "$METHOD" --backend "$b" "${CELL_ARGS[@]}" --out "$out")
    fi
  done
  find "$out" -name '*.json' -not -path '*/.*'
}
image_runs() {
  run_cells image "$WORK/image-runs"
  cache_untouched || { RESULT_NOTE="ran, but wrote to the image's cache"; FAILED=1; }
}

# The host side: the same commit, installed (no deps) into a folder ahead of the host venv's
# editable checkout on sys.path (setuptools' editable finder comes after the path finders), with
# a cache of its own: the records are the same code's, whatever the working tree holds now.
host_install() {
  rm -rf "$WORK/host-site"
  "$HOST_PYTHON" -m pip install --quiet --no-deps --no-build-isolation --target "$WORK/host-site" "$WORK/src"
  host_benchmark --help >/dev/null
  PYTHONPATH=$WORK/host-site "$HOST_PYTHON" -c \
    'import resbench, sys; assert resbench.__file__.startswith(sys.argv[1]), resbench.__file__; print("host:", resbench.__file__)' \
    "$WORK/host-site"
}
host_benchmark() {
  PYTHONPATH=$WORK/host-site RESBENCH_CACHE=$WORK/host-cache NUMBA_CACHE_DIR=$WORK/host-cache/numba \
    RESBENCH_GIT_COMMIT=$COMMIT OMP_NUM_THREADS=1 \
    "$HOST_PYTHON" -c 'import sys; from resbench.cli import main; sys.exit(main(sys.argv[1:]))' "$@"
}
host_runs() {
  run_cells host "$WORK/host-runs"
  if [ "$SMOKE_SUBMISSION" = 1 ]; then
    echo "--- ${SUB_CELL[*]} (host)"
    (cd "$WORK" && host_benchmark run "${SUB_CELL[@]}" --out "$WORK/host-runs")
  fi
}

compare() {
  "$HOST_PYTHON" "$REPO/docker/compare_records.py" "$WORK/host-runs" "$WORK/image-runs" \
    --json "$WORK/out/comparison.json" || { RESULT_NOTE="records differ"; FAILED=1; }
}

# verify's exit status is the verdict (0 verified, 1 not verified, 2 refused); 3 or more is a
# crash. Kept in out/, never fatal here: the board's rules are the leaderboard's business.
verify_in_image() {  # verify_in_image NAME SUBMISSION-DIR
  local name=$1 dir=$2 rc=0
  # a fresh output folder: verify updates an existing file, and one left by an earlier run
  # (KEEP=1) may be of another format
  rm -rf "$WORK/verify-$name"; mkdir -p "$WORK/verify-$name"; chown 1000:1000 "$WORK/verify-$name"
  ct "verify-$name" -v "$dir:/sub:ro" -v "$WORK/secret:/run/board-secret:ro" \
    -v "$WORK/verify-$name:/out" "$IMAGE" \
    leaderboard verify /sub/submission.json --secret-file /run/board-secret --hidden-sets 1 \
    --out /out/verifications.json || rc=$?
  echo "$rc" >"$WORK/out/verify-$name.rc"
  case $rc in
    0) RESULT_NOTE="exit 0: verified" ;;
    1) RESULT_NOTE="exit 1: not verified" ;;
    2) RESULT_NOTE="exit 2: refused" ;;
    *) RESULT_NOTE="exit $rc: crashed" ;;
  esac
  echo "verify ($name): $RESULT_NOTE"
}
make_secret() {
  [ -s "$WORK/secret" ] || head -c 32 /dev/urandom | base64 >"$WORK/secret"
  chmod 644 "$WORK/secret"   # readable by the container's uid 1000; removed with WORK
}
verify_committed() {  # a copy readable by uid 1000 (atomic writes leave files 0600)
  make_secret
  rm -rf "$WORK/committed-sub"
  cp -r "$REPO/$(dirname "$VERIFY_SUBMISSION")" "$WORK/committed-sub"
  chmod -R a+rX "$WORK/committed-sub"
  verify_in_image committed "$WORK/committed-sub"
}
smoke_submission() {  # its records go beside the cells' (image-runs), compared with the host's
  local d=$WORK/smoke
  rm -rf "$d"; mkdir -p "$d"; chown 1000:1000 "$d"
  # shellcheck disable=SC2016  # expanded in the container
  ct submission -v "$d:/work" -v "$WORK/image-runs:/work/runs-sub" --entrypoint bash "$IMAGE" \
    -euo pipefail -c '
    benchmark run "$@" --out runs-sub
    rec=$(find runs-sub -name "seed0-*.json" -not -path "*/.*" -path "*/residual-variance-gate/*")
    mkdir -p sub
    benchmark submit "$(dirname "$rec")" --method-name image-smoke --artifact "$rec" \
      --out sub/submission.json
    benchmark leaderboard validate sub/submission.json' bash "${SUB_CELL[@]}"
}
verify_smoke() {
  make_secret
  verify_in_image smoke "$WORK/smoke/sub"
}

# -- summary and cleanup ---------------------------------------------------------------------------
summary() {
  local rc=$1
  echo; echo "=== build_and_check summary (commit $COMMIT)"
  awk -F'\t' '{ printf "%-34s %9.1f s  %s\n", $1, $2 / 1000, $3 }' "$STEPS"
  mkdir -p "$(dirname "$RESULT")"
  "$HOST_PYTHON" - "$WORK" "$RESULT" "$rc" "$COMMIT" "$IMAGE" "$EPISODES" "$VERIFY_SUBMISSION" \
    "$([ "$SMOKE_SUBMISSION" = 1 ] && echo "${SUB_CELL[*]}")" "$BACKENDS" <<'EOF' || true
import json, platform, subprocess, sys, time
from pathlib import Path
work, result, rc, commit, image, episodes, verify_sub, sub_cell, backends = sys.argv[1:]
work = Path(work)
def tail(name, n=25):
    p = work / "logs" / f"{name}.log"
    return p.read_text(errors="replace").splitlines()[-n:] if p.exists() else None
def read(p):
    p = work / "out" / p
    return p.read_text().strip() if p.exists() else None
steps = []
for line in (work / "logs" / "steps.tsv").read_text().splitlines():
    name, ms, note = line.split("\t", 2)
    steps.append({"step": name, "seconds": round(int(ms) / 1000, 1), "result": note})
comparison = work / "out" / "comparison.json"
size = read("image_size")
podman = subprocess.run(["podman", "--version"], capture_output=True, text=True).stdout.strip()
out = {
    "commit": commit, "image": image, "exit_status": int(rc),
    "date": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
    "machine": {"cpus": __import__("os").cpu_count(), "platform": platform.platform(),
                "podman": podman},
    "cells": [f"benchmark run block-insertion promp --backend {b} --seeds 0 --set "
              f"protocol.eval_episodes={episodes} --set protocol.curve_episodes=1"
              for b in backends.split()] + ([f"benchmark run {sub_cell}"] if sub_cell else []),
    "cache_changes": {p.name[len("cache-resbench-check-"):-len(".diff")]:
                      len(p.read_text().splitlines())
                      for p in sorted((work / "logs").glob("cache-*.diff"))},
    "steps": steps,
    "build_steps": [{"step": a, "seconds": int(b)} for a, b in
                    (l.split("\t") for l in (read("build_steps.tsv") or "").splitlines())],
    "build_seconds": next((s["seconds"] for s in steps if s["step"] == "podman build"), None),
    "image_size_bytes": int(size) if size else None,
    "image_runs_tail": tail("run in the image"),
    "verify": {
        "committed": {"submission": verify_sub, "exit": read("verify-committed.rc"),
                      "output_tail": tail("verify committed submission")},
        "smoke": {"submission": "made in the image: residual-variance-gate, 1 training episode, "
                                "seeds 0 1 2, 3 episodes each",
                  "exit": read("verify-smoke.rc"), "output_tail": tail("verify smoke submission"),
                  "submission_output_tail": tail("smoke submission in the image")},
    },
    "host_runs_tail": tail("run on the host"),
    "comparison": json.loads(comparison.read_text()) if comparison.exists() else None,
    "build_log_tail": tail("podman build", 40),
}
Path(result).write_text(json.dumps(out, indent=1) + "\n")
print(f"summary: {result}")
EOF
}
cleanup() {
  local rc=$?
  [ -z "$CUR" ] || record "FAILED (exit $rc)"
  [ "$rc" != 0 ] || [ "$FAILED" = 0 ] || rc=1
  summary "$rc"
  if [ "$KEEP" = 1 ]; then
    echo "kept: $WORK; the image: CONTAINERS_CONF=$CONTAINERS_CONF" \
         "CONTAINERS_STORAGE_CONF=$CONTAINERS_STORAGE_CONF podman run --rm --network none $IMAGE list"
  else
    podman ps -aq | xargs -r podman rm -f >/dev/null 2>&1 || true
    podman images -aq | xargs -r podman rmi -f >/dev/null 2>&1 || true
    if findmnt -rn -o TARGET | grep -q -F "$WORK"; then
      echo "build_and_check: something is still mounted under $WORK; not deleting it" >&2
    else
      rm -rf --one-file-system "$WORK"
      echo "removed $WORK (images, containers, podman storage, rootfs, records)"
    fi
  fi
  echo "build_and_check: $([ "$rc" = 0 ] && echo PASS || echo "FAIL (exit $rc)")"
  exit "$rc"
}
trap cleanup EXIT

step "base image (debootstrap)" make_base
step "source (git archive)" source_tree
step "podman build" build_image
step "image size, benchmark list" image_size
step "run in the image" image_runs
step "verify committed submission" verify_committed
if [ "$SMOKE_SUBMISSION" = 1 ]; then
  step "smoke submission in the image" smoke_submission
  step "verify smoke submission" verify_smoke
fi
step "host install (same commit)" host_install
step "run on the host" host_runs
step "compare host vs image" compare
exit 0
}
