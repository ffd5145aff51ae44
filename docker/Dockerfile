# syntax=docker/dockerfile:1
# mien's image: the server (REST, websockets, the web client at /) as `mien serve`.
#   docker build -f docker/Dockerfile -t mien .        (from the repository root)
#   docker run -p 8000:8000 -v mien-data:/data mien
# Three stages: the browser's face tracker from npm (package-lock.json, `npm ci`), the
# wheel of this checkout (the web client and face data are inside it), and a slim runtime
# that installs the wheel and runs as an unprivileged user. docs/DEPLOY.md says what is
# tested of this file without a Docker daemon (tests/test_wheel.py runs its install and
# entrypoint steps in a fresh venv).

FROM node:20-bookworm-slim AS vendor
WORKDIR /vendor
COPY package.json package-lock.json ./
RUN npm ci --omit=dev --no-audit --no-fund

FROM python:3.11-slim-bookworm AS wheel
WORKDIR /src
COPY . .
RUN pip wheel --no-cache-dir --no-deps --wheel-dir /wheels .

FROM python:3.11-slim-bookworm
ENV PYTHONDONTWRITEBYTECODE=1 \
    PYTHONUNBUFFERED=1 \
    PIP_NO_CACHE_DIR=1 \
    PIP_DISABLE_PIP_VERSION_CHECK=1
RUN useradd --system --uid 10001 --user-group --home-dir /data --no-create-home mien \
 && mkdir -p /data /opt/mien \
 && chown mien:mien /data
COPY --from=wheel /wheels /wheels
RUN pip install "$(ls /wheels/mien-*.whl)[postgres]" && rm -rf /wheels
COPY --from=vendor /vendor/node_modules /opt/mien/node_modules
ENV MIEN_HOST=0.0.0.0 \
    MIEN_PORT=8000 \
    MIEN_DATA_DIR=/data \
    MIEN_NODE_MODULES=/opt/mien/node_modules
USER mien
WORKDIR /data
VOLUME ["/data"]
EXPOSE 8000
# SIGTERM drains (readyz 503, websockets closed with 1012, exit 0 within MIEN_DRAIN_S)
STOPSIGNAL SIGTERM
HEALTHCHECK --interval=10s --timeout=3s --start-period=60s --retries=3 \
  CMD ["python", "-c", "import os, urllib.request; urllib.request.urlopen('http://127.0.0.1:%s/healthz' % os.environ.get('MIEN_PORT', '8000'), timeout=2)"]
ENTRYPOINT ["mien"]
CMD ["serve"]
