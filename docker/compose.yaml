# mien with PostgreSQL and Redis (docs/DEPLOY.md). From the repository root:
#   docker compose -f docker/compose.yaml up --build                    one node: http://localhost:8000
#   docker compose -f docker/compose.yaml --profile cluster up --build  + 2 nodes and haproxy: http://localhost:8080
# `migrate` brings the database schema to the newest revision once, before any node starts;
# the nodes share the database, Redis (rooms across nodes) and the /data volume (the token
# secret, made on first start unless MIEN_SECRET is set).

x-mien: &mien
  image: mien:latest
  build:
    context: ..
    dockerfile: docker/Dockerfile
  environment: &mien-env
    MIEN_DATABASE_URL: postgresql+asyncpg://mien:${POSTGRES_PASSWORD:-mien}@postgres:5432/mien
    MIEN_REDIS_URL: redis://redis:6379/0
    MIEN_PUBLIC_URL: ${MIEN_PUBLIC_URL:-http://localhost:8000}
    MIEN_SECRET: ${MIEN_SECRET:-}
    # X-Forwarded-For is believed from haproxy only (its fixed address below)
    MIEN_TRUSTED_PROXIES: 172.28.0.10
    MIEN_DRAIN_S: "10"
  volumes:
    - mien-data:/data
  networks:
    - mien
  restart: unless-stopped
  # more than MIEN_DRAIN_S: Docker's SIGKILL must never cut a drain short
  stop_grace_period: 15s

services:
  postgres:
    image: postgres:16-bookworm
    environment:
      POSTGRES_USER: mien
      POSTGRES_PASSWORD: ${POSTGRES_PASSWORD:-mien}
      POSTGRES_DB: mien
    volumes:
      - postgres-data:/var/lib/postgresql/data
    networks:
      - mien
    healthcheck:
      test: ["CMD-SHELL", "pg_isready -U mien -d mien"]
      interval: 5s
      timeout: 3s
      retries: 10
      start_period: 10s
    restart: unless-stopped

  redis:
    image: redis:7-bookworm
    # rooms are live state: nothing to keep on disk
    command: ["redis-server", "--save", "", "--appendonly", "no"]
    networks:
      - mien
    healthcheck:
      test: ["CMD", "redis-cli", "ping"]
      interval: 5s
      timeout: 3s
      retries: 10
    restart: unless-stopped

  migrate:
    <<: *mien
    command: ["migrate"]
    restart: "no"
    depends_on:
      postgres:
        condition: service_healthy

  mien:
    <<: *mien
    command: ["serve"]
    ports:
      - "8000:8000"
    depends_on: &mien-deps
      postgres:
        condition: service_healthy
      redis:
        condition: service_healthy
      migrate:
        condition: service_completed_successfully

  mien2:
    <<: *mien
    command: ["serve"]
    profiles: ["cluster"]
    depends_on: *mien-deps

  mien3:
    <<: *mien
    command: ["serve"]
    profiles: ["cluster"]
    depends_on: *mien-deps

  haproxy:
    image: haproxy:2.6
    profiles: ["cluster"]
    volumes:
      - ./haproxy.cfg:/usr/local/etc/haproxy/haproxy.cfg:ro
    environment:
      MIEN_LB_BIND: ":8080"
      MIEN_LB_STATS: ":8404"
      MIEN_LB_MAXCONN: "30000"
      MIEN_NODE1: mien:8000
      MIEN_NODE2: mien2:8000
      MIEN_NODE3: mien3:8000
    ulimits:
      nofile: 65536
    ports:
      - "8080:8080"
      - "127.0.0.1:8404:8404"
    networks:
      mien:
        ipv4_address: 172.28.0.10
    depends_on:
      mien:
        condition: service_healthy
      mien2:
        condition: service_healthy
      mien3:
        condition: service_healthy
    restart: unless-stopped

networks:
  mien:
    ipam:
      config:
        - subnet: 172.28.0.0/24

volumes:
  mien-data:
  postgres-data:
