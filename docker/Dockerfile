# Reproducible evaluation image: the benchmark on CPU, headless, no downloads at run time.
#   docker build -f docker/Dockerfile -t resbench .
#   docker run --rm -v "$PWD/runs:/work/runs" resbench run block-insertion promp --seeds 0 1 2
FROM python:3.11.7-slim-bookworm

# The CPU build of torch (the default wheel on PyPI for Linux x86_64 is a multi-GB CUDA build).
ARG TORCH_INDEX_URL=https://download.pytorch.org/whl/cpu
ARG RESBENCH_GIT_COMMIT=unknown

ENV PIP_NO_CACHE_DIR=1 \
    PYTHONDONTWRITEBYTECODE=1 \
    RESBENCH_GIT_COMMIT=${RESBENCH_GIT_COMMIT} \
    RESBENCH_CACHE=/opt/resbench-cache \
    OMP_NUM_THREADS=1

# Debian package versions follow the pinned base image's release; not pinned one by one.
# hadolint ignore=DL3008
RUN apt-get update \
    && apt-get install -y --no-install-recommends libgl1 libglib2.0-0 libgomp1 \
    && rm -rf /var/lib/apt/lists/*

WORKDIR /opt/resbench
COPY . .
# Same install steps as CI (scripts/install.sh), into the image's Python.
RUN RESBENCH_NO_VENV=1 RESBENCH_EXTRAS=test TORCH_INDEX_URL=${TORCH_INDEX_URL} \
        bash scripts/install.sh \
    && python -c "from resbench.tasks.robots.panda import build_panda_urdf; build_panda_urdf()"

WORKDIR /work
ENTRYPOINT ["benchmark"]
CMD ["list"]
