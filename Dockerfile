# CPU image that runs the README's quickstart (`make demo`) and the pipeline (`dvc repro`, `make smoke`).
#   docker build -t refineany3d .
# The real KITTI frames live beside the repository (dvc.yaml reads ../shared/data/real/...); mount
# the shared folder at /shared, which is ../shared as seen from /app:
#   docker run --rm -v /path/to/shared:/shared:ro refineany3d                     # make demo
#   docker run --rm -v /path/to/shared:/shared:ro refineany3d make smoke          # the whole pipeline, smoke profile
#   docker run --rm -v /path/to/shared:/shared:ro -v $PWD/out:/app/runs refineany3d .venv/bin/dvc repro
# The CUDA variant (vLLM / training on GPUs) is described in docs/scaling.md ("Docker").
FROM python:3.11-slim

# make: the README's commands; git: `make smoke` lists the files of the checkout; libgomp1: OpenMP
# runtime of the CPU wheels. Versions follow the pinned Debian release of the base image.
# hadolint ignore=DL3008
RUN apt-get update \
    && apt-get install -y --no-install-recommends make git libgomp1 \
    && rm -rf /var/lib/apt/lists/*

RUN useradd --create-home --uid 1000 app
WORKDIR /app
RUN chown app:app /app
USER 1000:1000

# The CPU wheels of torch / torchvision come from PyTorch's CPU index (2.14.1+cpu satisfies the
# pyproject pin ==2.14.1 and sorts above the CUDA build of PyPI); never the multi-GB CUDA default.
# Quiet and offline at run time: no telemetry (DVC, Prefect), no Hugging Face hub access.
ENV PIP_EXTRA_INDEX_URL=https://download.pytorch.org/whl/cpu \
    PIP_NO_CACHE_DIR=1 \
    PIP_DISABLE_PIP_VERSION_CHECK=1 \
    HF_HUB_OFFLINE=1 \
    DVC_NO_ANALYTICS=1 \
    PREFECT_SERVER_ANALYTICS_ENABLED=false

# Dependencies first (a layer that survives code edits), then the code.
COPY --chown=app:app pyproject.toml README.md Makefile ./
COPY --chown=app:app src ./src
RUN python -m venv .venv \
    && .venv/bin/pip install -e '.[dev]' \
    && touch .venv/.installed

COPY --chown=app:app . .
# .dockerignore leaves .git out: DVC runs without an SCM here (config.local is not in the build context).
RUN .venv/bin/dvc config --local core.no_scm true \
    && touch .venv/.installed

CMD ["make", "demo"]
