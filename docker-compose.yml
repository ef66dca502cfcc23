# Apex on one Docker host: PostgreSQL, two coordinators on it, and a worker
# fleet that scales. First `cp .env.example .env` and replace its values, then
#
#     docker compose up -d --build --scale worker=4
#
# Clients reach the coordinators on the host's ports 8080 and 8081, on
# 127.0.0.1 only unless PUBLISH_ADDRESS (in .env) says otherwise. Workers
# have no ports: they only call out, and fail over between the coordinators.
# Each worker container evaluates on WORKER_THREADS threads and is limited to
# as many CPUs.
# tests/deploy_files.rs checks this file against the `apex` CLI.

name: apex

x-coordinator: &coordinator
  image: apex:0.1.0
  build: .
  restart: unless-stopped
  # APEX_ADMIN_TOKEN and APEX_WORKER_TOKEN (see .env.example).
  env_file: .env
  environment:
    # The URL holds no password: the coordinator takes it from PGPASSWORD, so
    # an `@`, `/` or `:` in it cannot break the URL (and `ps` never shows it).
    APEX_DATABASE_URL: postgres://apex@postgres:5432/apex
    PGPASSWORD: ${POSTGRES_PASSWORD:?set POSTGRES_PASSWORD in .env}
    RUST_LOG: info
  command: ["serve", "--bind", "0.0.0.0:8080", "--lease-ms", "60000", "--heartbeat-ms", "10000"]
  depends_on:
    postgres:
      condition: service_healthy
  # The image has no curl: bash's /dev/tcp asks /readyz (200 once the database answers).
  healthcheck:
    test: ["CMD", "bash", "-c", "exec 3<>/dev/tcp/127.0.0.1/8080 && printf 'GET /readyz HTTP/1.0\\r\\n\\r\\n' >&3 && head -n1 <&3 | grep -q ' 200 '"]
    interval: 10s
    timeout: 5s
    retries: 3
    start_period: 10s
  deploy:
    resources:
      limits:
        cpus: "1"
        memory: 512M

services:
  postgres:
    image: postgres:16-bookworm
    restart: unless-stopped
    environment:
      POSTGRES_USER: apex
      POSTGRES_DB: apex
      POSTGRES_PASSWORD: ${POSTGRES_PASSWORD:?set POSTGRES_PASSWORD in .env}
    volumes:
      - pgdata:/var/lib/postgresql/data
    deploy:
      resources:
        limits:
          cpus: "2"
          memory: 1G
    healthcheck:
      test: ["CMD", "pg_isready", "-U", "apex", "-d", "apex"]
      interval: 5s
      timeout: 5s
      retries: 10

  # Two stateless coordinators on one database (they share the work through
  # PostgreSQL's row locks and a compare-and-swap on each job).
  coordinator-1:
    <<: *coordinator
    ports:
      - "${PUBLISH_ADDRESS:-127.0.0.1}:8080:8080"

  coordinator-2:
    <<: *coordinator
    ports:
      - "${PUBLISH_ADDRESS:-127.0.0.1}:8081:8080"

  # `docker compose up --scale worker=N`: no container name, no ports.
  worker:
    image: apex:0.1.0
    build: .
    restart: unless-stopped
    environment:
      # The fleet-wide worker token that the coordinators read from .env.
      APEX_TOKEN: ${APEX_WORKER_TOKEN:?set APEX_WORKER_TOKEN in .env}
      RUST_LOG: info
    command: ["worker", "--coordinator", "http://coordinator-1:8080,http://coordinator-2:8080", "--threads", "${WORKER_THREADS:-2}", "--grace-s", "10", "--alive-file", "/tmp/apex-worker.alive"]
    # Let the batch in hand finish and be reported on `docker compose stop`.
    stop_grace_period: 15s
    deploy:
      resources:
        limits:
          cpus: "${WORKER_THREADS:-2}"
          memory: 1G
    # The worker rewrites the file each time its loop turns (lease requests,
    # retries, heartbeats while it evaluates): older than 120 s, it is stuck.
    healthcheck:
      test: ["CMD", "bash", "-c", "test $(( $(date +%s) - $(cat /tmp/apex-worker.alive) )) -lt 120"]
      interval: 30s
      timeout: 5s
      retries: 3
      start_period: 10s
    depends_on:
      coordinator-1:
        condition: service_healthy
      coordinator-2:
        condition: service_healthy

volumes:
  pgdata:
