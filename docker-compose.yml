# The scaled-out deployment: PostgreSQL, Redis, a one-shot migration, web servers and workers.
#
#   docker compose up -d --build                  # http://localhost:8000
#   docker compose up -d --scale worker=4         # more workers (any number, any time)
#   docker compose up -d --scale web=3 && docker compose restart proxy
#
# Every app container is the same image (Dockerfile) with another command. The originals of
# the uploads live in MinIO (TPMS_BLOB_URL, an S3-compatible object store every replica
# reaches), so any web replica serves any drive's file; the `uploads` volume at TPMS_DATA_DIR
# holds only uploads still arriving. Set TPMS_POSTGRES_PASSWORD and TPMS_MINIO_PASSWORD in the
# environment or an .env file beside this file for anything but a trial.
#
# The first admin (prints a password and an API token):
#   docker compose run --rm web python -m app users create NAME --role admin
# or set TPMS_BOOTSTRAP_TOKEN (32+ characters) for automation that must act before any user.
name: tpms

x-app: &app
  build: .
  image: tpms-dashboard:latest
  restart: unless-stopped
  environment:
    TPMS_DATA_DIR: /data
    TPMS_DATABASE_URL: postgresql+psycopg://tpms:${TPMS_POSTGRES_PASSWORD:-tpms}@postgres:5432/tpms
    TPMS_QUEUE_URL: redis://redis:6379/0
    TPMS_QUEUE_NAME: tpms
    TPMS_BLOB_URL: s3://tpms/blobs
    # boto3's own settings: the MinIO endpoint and its credentials.
    AWS_ENDPOINT_URL: http://minio:9000
    AWS_ACCESS_KEY_ID: tpms
    AWS_SECRET_ACCESS_KEY: ${TPMS_MINIO_PASSWORD:-tpms-minio}
    AWS_DEFAULT_REGION: us-east-1
    TPMS_DB_POOL_SIZE: "5"
    TPMS_DB_MAX_OVERFLOW: "10"
    TPMS_WORKERS: "1"
    TPMS_BOOTSTRAP_TOKEN: ${TPMS_BOOTSTRAP_TOKEN:-}
    # The client's address and scheme are taken from X-Forwarded-For/-Proto only when the
    # proxy sent them: from its fixed address on the `edge` network. Anything else that
    # reaches a web server (another container) cannot forge its address past the per-address
    # login and rate limits.
    TPMS_FORWARDED_ALLOW_IPS: &proxy_ip 172.30.251.2
  volumes:
    - uploads:/data
  depends_on:
    postgres:
      condition: service_healthy
    redis:
      condition: service_healthy
    minio:
      condition: service_healthy
    migrate:
      condition: service_completed_successfully

services:
  postgres:
    image: postgres:15
    restart: unless-stopped
    environment:
      POSTGRES_USER: tpms
      POSTGRES_PASSWORD: ${TPMS_POSTGRES_PASSWORD:-tpms}
      POSTGRES_DB: tpms
    volumes:
      - pgdata:/var/lib/postgresql/data
    healthcheck:
      test: ["CMD-SHELL", "pg_isready -U tpms -d tpms"]
      interval: 2s
      timeout: 5s
      retries: 30

  redis:
    image: redis:7
    restart: unless-stopped
    # The queue holds only wake-ups (the job state is in PostgreSQL), but an append-only file
    # keeps them across a restart of Redis anyway.
    command: ["redis-server", "--appendonly", "yes"]
    volumes:
      - redisdata:/data
    healthcheck:
      test: ["CMD", "redis-cli", "ping"]
      interval: 2s
      timeout: 5s
      retries: 30

  # The blob store: originals of the uploads (the app creates its bucket).
  minio:
    image: minio/minio:RELEASE.2025-04-22T22-12-26Z
    restart: unless-stopped
    command: ["server", "/data", "--console-address", ":9001"]
    environment:
      MINIO_ROOT_USER: tpms
      MINIO_ROOT_PASSWORD: ${TPMS_MINIO_PASSWORD:-tpms-minio}
    volumes:
      - blobdata:/data
    healthcheck:
      test: ["CMD", "mc", "ready", "local"]
      interval: 2s
      timeout: 5s
      retries: 30

  # Once, before any web server or worker starts (they would also migrate, under a lock); it
  # also moves a data directory's originals of the layout before the blob store into it.
  migrate:
    <<: *app
    restart: "no"
    command: ["python", "-m", "app", "migrate"]
    depends_on:
      postgres:
        condition: service_healthy
      redis:
        condition: service_healthy
      minio:
        condition: service_healthy

  web:
    <<: *app
    command: ["python", "-m", "app", "serve", "--host", "0.0.0.0", "--port", "8000", "--no-worker"]
    expose:
      - "8000"
    networks: [default, edge]
    healthcheck:
      test:
        - CMD
        - python
        - -c
        - "import urllib.request; urllib.request.urlopen('http://127.0.0.1:8000/healthz', timeout=4)"
      interval: 5s
      timeout: 5s
      retries: 12

  worker:
    <<: *app
    command: ["python", "-m", "app", "worker"]
    # SIGTERM hands the running job back to the queue; give it time to say so.
    stop_grace_period: 30s

  # One address for however many web replicas (nginx resolves `web` to all of them at start).
  proxy:
    image: nginx:1.27
    restart: unless-stopped
    ports:
      - "${TPMS_PORT:-8000}:8000"
    networks:
      edge:
        ipv4_address: *proxy_ip
    configs:
      - source: nginx
        target: /etc/nginx/conf.d/default.conf
    depends_on:
      web:
        condition: service_healthy

configs:
  nginx:
    content: |
      upstream tpms_web { server web:8000; }
      server {
        listen 8000;
        client_max_body_size 0;  # the app enforces TPMS_MAX_UPLOAD_MB itself, while streaming
        proxy_request_buffering off;
        location / {
          proxy_pass http://tpms_web;
          proxy_set_header Host $$host;
          proxy_set_header X-Forwarded-For $$remote_addr;
          proxy_set_header X-Forwarded-Proto $$scheme;
          proxy_read_timeout 300s;
        }
      }

# The proxy and the web servers only: the proxy's address on it is the one trusted for
# forwarded headers (TPMS_FORWARDED_ALLOW_IPS).
networks:
  edge:
    ipam:
      config:
        - subnet: 172.30.251.0/24

volumes:
  pgdata:
  redisdata:
  blobdata:
  uploads:
