# robocal for many cells: one PostgreSQL, one workbench (API and dashboard, no solver processes:
# ROBOCAL_WORKERS=0) and any number of solver containers (`robocal worker`), which claim jobs
# from the database (SELECT ... FOR UPDATE SKIP LOCKED), so each job runs once.
#
#   start (PostgreSQL, the workbench on 127.0.0.1:8000, two workers):
#     ROBOCAL_API_TOKEN=$(openssl rand -hex 16) ROBOCAL_DB_PASSWORD=$(openssl rand -hex 16) \
#       docker compose -f docker/compose.postgres.yaml up -d --build --scale worker=2
#   scale up or down (same two variables set; running jobs of a stopped worker are recovered):
#     docker compose -f docker/compose.postgres.yaml up -d --scale worker=4
#
# Keep both values (e.g. in a root-only .env file next to this one): compose refuses to start
# without them, and the database keeps the password it was created with. Use letters and digits
# for ROBOCAL_DB_PASSWORD: it goes into a URL unescaped.
#
# Data: the database in the named volume robocal-pg (back it up with
# `docker compose -f docker/compose.postgres.yaml exec -T postgres pg_dump -U robocal robocal > robocal.sql`);
# robocal-data holds the workbench's scratch only. The workbench runs the migrations at start,
# so the workers wait for it to be healthy.
#
# A worker on another machine joins through the database alone (it needs no API):
#     ROBOCAL_DATABASE_URL=postgresql+psycopg://robocal:<password>@central-host:5432/robocal robocal worker
# for which PostgreSQL must be published on an interface that machine reaches (see `ports` below).
name: robocal-cells

x-robocal-database: &robocal-database
  ROBOCAL_DATABASE_URL: postgresql+psycopg://robocal:${ROBOCAL_DB_PASSWORD:?set ROBOCAL_DB_PASSWORD}@postgres:5432/robocal

services:
  postgres:
    image: postgres:15.10-bookworm
    restart: unless-stopped
    environment:
      POSTGRES_DB: robocal
      POSTGRES_USER: robocal
      POSTGRES_PASSWORD: ${ROBOCAL_DB_PASSWORD:?set ROBOCAL_DB_PASSWORD to the database password}
    # not published: the workbench and the workers reach it on the compose network. For workers on
    # other machines, publish it on the cell network's interface only (not 0.0.0.0), e.g.
    # ports:
    #   - "10.0.0.5:5432:5432"
    volumes:
      - robocal-pg:/var/lib/postgresql/data
    healthcheck:
      # over TCP: during its first start the image runs a temporary server on the socket alone
      test: ["CMD", "pg_isready", "-h", "127.0.0.1", "-U", "robocal", "-d", "robocal"]
      interval: 10s
      timeout: 5s
      start_period: 30s
      retries: 5
    stop_grace_period: 60s

  workbench:
    build: &robocal-build
      context: ..
      dockerfile: docker/Dockerfile
    image: robocal-workbench:0.1.0
    init: true
    restart: unless-stopped
    environment:
      <<: *robocal-database
      ROBOCAL_WORKERS: "0"
      ROBOCAL_API_TOKEN: ${ROBOCAL_API_TOKEN:?set ROBOCAL_API_TOKEN to the token that writes must send}
    ports:
      - "127.0.0.1:8000:8000"
      - "127.0.0.1:8080:8080"   # the 3D viewer (the run page embeds it)
    volumes:
      - robocal-data:/data
    depends_on:
      postgres:
        condition: service_healthy
    healthcheck:
      test: ["CMD", "python", "-c", "import urllib.request; urllib.request.urlopen('http://127.0.0.1:8000/api/health', timeout=4)"]
      interval: 30s
      timeout: 5s
      start_period: 60s
      retries: 3
    stop_grace_period: 20s

  worker:
    # no container_name and no ports: `--scale worker=N` starts N of these
    build: *robocal-build   # the workbench's image (a cached build): never pulled from a registry
    image: robocal-workbench:0.1.0
    init: true
    restart: unless-stopped
    command: ["robocal", "worker", "--alive-file", "/tmp/robocal-worker.alive"]
    environment:
      <<: *robocal-database
    depends_on:
      postgres:
        condition: service_healthy
      workbench:
        condition: service_healthy
    healthcheck:
      # the worker touches the file every 5 s while its dispatcher runs and the database answers
      test: ["CMD", "python", "-c", "import os, sys, time; sys.exit(0 if time.time() - os.stat('/tmp/robocal-worker.alive').st_mtime < 30 else 1)"]
      interval: 15s
      timeout: 5s
      start_period: 30s
      retries: 3
    stop_grace_period: 30s

volumes:
  robocal-pg:
  robocal-data:
