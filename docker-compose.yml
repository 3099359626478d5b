# Scale-out deployment: PostgreSQL, Redis, the API, any number of Celery workers, the viewer.
#   TIGRASP_ADMIN_KEY=$(python -c "import secrets; print(secrets.token_urlsafe(32))") docker compose up --scale worker=4
# API on http://127.0.0.1:8000 (docs at /docs), viewer on http://127.0.0.1:8080.
x-tigrasp-env: &tigrasp-env
  TIGRASP_DATABASE_URL: postgresql+psycopg://tigrasp:tigrasp@postgres:5432/tigrasp
  TIGRASP_QUEUE: celery
  TIGRASP_REDIS_URL: redis://redis:6379/0
  TIGRASP_BLAS_THREADS: "1"

services:
  postgres:
    image: postgres:16
    environment:
      POSTGRES_USER: tigrasp
      POSTGRES_PASSWORD: tigrasp
      POSTGRES_DB: tigrasp
    volumes:
      - pgdata:/var/lib/postgresql/data
    healthcheck:
      test: ["CMD-SHELL", "pg_isready -U tigrasp -d tigrasp"]
      interval: 5s
      timeout: 3s
      retries: 20

  redis:
    image: redis:7
    command: ["redis-server", "--appendonly", "yes"]
    volumes:
      - redisdata:/data
    healthcheck:
      test: ["CMD", "redis-cli", "ping"]
      interval: 5s
      timeout: 3s
      retries: 20

  api:
    build: .
    image: tigrasp:latest
    command: ["tigrasp", "serve", "--host", "0.0.0.0", "--port", "8000", "--dataset", "/app/data/dataset"]
    environment:
      <<: *tigrasp-env
      TIGRASP_ADMIN_KEY: ${TIGRASP_ADMIN_KEY:?set TIGRASP_ADMIN_KEY to the admin key you want}
    ports:
      - "127.0.0.1:8000:8000"
    depends_on:
      postgres:
        condition: service_healthy
      redis:
        condition: service_healthy
    restart: unless-stopped

  worker:
    build: .  # the api's image: built once, named here too so that compose never tries to pull it
    image: tigrasp:latest
    command: ["tigrasp", "worker"]
    environment: *tigrasp-env
    # SIGTERM lets a worker finish its job (a cold reference's first job takes 10-30 s); killed sooner, the
    # job waits TIGRASP_STALE_AFTER_SECONDS to be requeued and spends one of its attempts
    stop_grace_period: 90s
    depends_on:
      api:
        condition: service_healthy
    healthcheck:
      disable: true
    restart: unless-stopped
    deploy:
      replicas: 2

  viewer:
    build: .
    image: tigrasp:latest
    command: ["tigrasp", "viewer", "--api", "http://api:8000", "--host", "0.0.0.0", "--port", "8080"]
    ports:
      - "127.0.0.1:8080:8080"
    depends_on:
      api:
        condition: service_healthy
    healthcheck:
      disable: true
    restart: unless-stopped

volumes:
  pgdata:
  redisdata:
