# Reproducible evaluation image: the benchmark on CPU, headless, runtime dependencies only (no test
# extras), every Python package pinned by requirements.lock, caches built in, runs as a non-root
# user and needs no network at run time.
#
#   docker build -f docker/Dockerfile --build-arg RESBENCH_GIT_COMMIT="$(git rev-parse HEAD)" -t resbench .
#   docker run --rm --network none -v "$PWD/sub:/sub" -e RESBENCH_BOARD_SECRET resbench \
#       leaderboard verify /sub/submission.json --out /sub/verifications.json
#   docker run --rm --network none -v "$PWD/runs:/work/runs" resbench \
#       run block-insertion promp --seeds 0 1 2
#
# verify re-runs the policy artifact lying beside submission.json on hidden seeds derived from the
# operator's secret (-e passes the host's RESBENCH_BOARD_SECRET without printing it; or mount a
# file and add --secret-file). Build from a clean checkout: RESBENCH_GIT_COMMIT is what the records
# call the commit (their source_hash says what the code is either way). The user is uid 1000: a
# mounted folder it writes to (sub/, runs/) must be writable by it (or add
# --user "$(id -u):$(id -g)"; runs of non-default task configs then also need a writable cache,
# e.g. -e RESBENCH_CACHE=/work/runs/cache, as they build new cache entries).
# The install steps are scripts/install.sh's runtime mode (tests/test_docker.py checks it), and
# docker/rootfs_smoke.sh runs them in a Debian bookworm chroot where no Docker engine exists.
# docker/build_and_check.sh builds this file with podman on a local bookworm base (--from), runs
# the commands above in it and compares its records with the host's.
# Layers go from the least to the most often changed: system packages, the locked dependencies
# (only the lock, constraints.txt and the install script are copied for them), the package sources,
# the caches, the commit.
FROM python:3.11.7-slim-bookworm

# The CPU build of torch (the default wheel on PyPI for Linux x86_64 is a multi-GB CUDA build).
ARG TORCH_INDEX_URL=https://download.pytorch.org/whl/cpu
# Build-time only (ARGs, not kept in the image): a local folder of wheels holding torch's CPU wheel
# and the CA bundle pip must trust, each mounted with `podman build --volume` (empty: unused; set
# TORCH_INDEX_URL= then, so that torch comes from the folder). docker/build_and_check.sh sets them.
ARG PIP_FIND_LINKS
ARG PIP_CERT

ENV PIP_NO_CACHE_DIR=1 \
    PIP_DISABLE_PIP_VERSION_CHECK=1 \
    PIP_ROOT_USER_ACTION=ignore \
    PYTHONDONTWRITEBYTECODE=1 \
    RESBENCH_CACHE=/opt/resbench-cache \
    NUMBA_CACHE_DIR=/opt/resbench-cache/numba \
    OMP_NUM_THREADS=1

# Debian package versions follow the pinned base image's release; not pinned one by one.
# hadolint ignore=DL3008
RUN apt-get update \
    && apt-get install -y --no-install-recommends libgl1 libglib2.0-0 libgomp1 \
    && rm -rf /var/lib/apt/lists/*

# The non-root user that builds the caches and runs the benchmark; it owns the cache and /work.
RUN useradd --no-log-init --create-home --uid 1000 --user-group resbench \
    && mkdir -p /opt/resbench-cache /work \
    && chown resbench:resbench /opt/resbench-cache /work

WORKDIR /opt/resbench
# 1. The locked dependencies: rebuilt only when the lock, the constraints or the script change.
COPY requirements.lock constraints.txt ./
COPY scripts/install.sh scripts/
RUN TORCH_INDEX_URL=${TORCH_INDEX_URL} bash scripts/install.sh runtime --lock requirements.lock --only deps

# 2. The package (setup.cfg's package_dir folders), without dependencies, then `pip check`.
COPY setup.cfg pyproject.toml README.md ./
COPY benchmark/ benchmark/
COPY core/ core/
COPY tasks/ tasks/
COPY baselines/ baselines/
COPY leaderboard/ leaderboard/
RUN bash scripts/install.sh runtime --lock requirements.lock --only package \
    && rm -rf build

# 3. Caches of every registered task (assets on each engine, demonstrations), as the user.
COPY docker/warm_caches.py docker/
USER 1000:1000
RUN python docker/warm_caches.py

# 4. The commit, last: it changes with every commit and invalidates nothing above.
ARG RESBENCH_GIT_COMMIT=
ENV RESBENCH_GIT_COMMIT=${RESBENCH_GIT_COMMIT}
WORKDIR /work
ENTRYPOINT ["benchmark"]
CMD ["list"]
