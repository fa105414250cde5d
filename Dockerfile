# CPU image that runs the README's quickstart. Build: docker build -t refineany3d .
# Run the demo with the real frames mounted beside the repo:
#   docker run --rm -v /path/to/shared:/shared refineany3d make demo REAL=/shared/data/real
FROM python:3.11-slim

RUN apt-get update \
    && apt-get install -y --no-install-recommends make git \
    && rm -rf /var/lib/apt/lists/*

WORKDIR /app
# The CPU wheel of torch comes from PyTorch's CPU index, never the CUDA default.
ENV PIP_EXTRA_INDEX_URL=https://download.pytorch.org/whl/cpu \
    PIP_NO_CACHE_DIR=1 \
    HF_HUB_OFFLINE=1

COPY pyproject.toml README.md Makefile ./
COPY src ./src
RUN python -m venv .venv && .venv/bin/pip install -e '.[dev]' && touch .venv/.installed

COPY . .
CMD ["make", "demo"]
