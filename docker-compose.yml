# The REST service with its SQLite database on a named volume, and the paper's experiments as a
# one-off job; its tables land on the named volume ccmpc-results (created owned by the image's
# user, so the job can write it; a bind mount of a missing ./results would be created owned by
# root). Run it and copy the tables out:
#   docker compose --profile experiments run --name ccmpc-sweep sweep
#   docker cp ccmpc-sweep:/results ./results && docker rm ccmpc-sweep
# Create a token inside the running service:
#   docker compose exec service ccmpc token create --name ops --scope write
# Closed-loop runs and sweeps on a dask cluster beside the service (profile "dask"):
#   CCMPC_EXECUTOR=tcp://dask-scheduler:8786 docker compose --profile dask up
# Several instances on PostgreSQL (profile "cluster", docs/deployment.md): the database, two
# service instances sharing it (jobs claimed once, one leader for the loop and the ingestion)
# and the dask cluster doing the runs:
#   POSTGRES_PASSWORD=... docker compose --profile cluster up   (a password of your own: there
#   is no default, and PostgreSQL refuses to start without one)
# The dask scheduler takes work from anyone who reaches it (no authentication, no TLS): it and
# its workers sit on the internal network "dask" alone with the services that use them, and
# its port is published nowhere (docs/deployment.md says what must stay private).
# The plant's gateway beside the service (profile "plant", docs/gateway.md): its gateway.toml
# (and certificates) in ./gateway, with state = "/var/lib/ccmpc-gateway/gw.db" and the service
# at http://service:8000; its two tokens from the environment:
#   CCMPC_OBSERVE_TOKEN=... CCMPC_OPERATE_TOKEN=... docker compose --profile plant up
services:
  service:
    build: .
    command: ["serve", "--host", "0.0.0.0", "--port", "8000"]
    environment:
      CCMPC_DATABASE: /data/ccmpc.db
      CCMPC_WORKDIR: /data/work
      CCMPC_WORKERS: "2"
      CCMPC_EXECUTOR: ${CCMPC_EXECUTOR:-local}
    ports:
      - "127.0.0.1:8000:8000"
    networks: [default, dask]
    volumes:
      - ccmpc-data:/data
    healthcheck:
      test: ["CMD", "python", "-c", "import urllib.request; urllib.request.urlopen('http://127.0.0.1:8000/api/v1/health/ready', timeout=3)"]
      interval: 30s
      timeout: 5s
      retries: 3
    restart: unless-stopped

  gateway:
    build: .
    profiles: ["plant"]
    command: ["gateway", "--config", "/etc/ccmpc-gateway/gateway.toml"]
    environment:
      CCMPC_OBSERVE_TOKEN: ${CCMPC_OBSERVE_TOKEN:-}
      CCMPC_OPERATE_TOKEN: ${CCMPC_OPERATE_TOKEN:-}
    volumes:
      - ./gateway:/etc/ccmpc-gateway:ro
      - ccmpc-gateway:/var/lib/ccmpc-gateway   # the disk queue survives a new container
    # no depends_on: the gateway drives the plant (the safe rule) while the service is away
    restart: unless-stopped

  sweep:
    build: .
    profiles: ["experiments"]
    command: ["sweep", "--family", "paper", "--event", "oct2005", "--workers", "2", "--out", "/results"]
    volumes:
      - ccmpc-results:/results

  dask-scheduler:
    build: .
    profiles: ["dask", "cluster"]
    entrypoint: ["dask"]
    command: ["scheduler", "--host", "0.0.0.0", "--port", "8786", "--no-dashboard"]
    networks: [dask]

  dask-worker:
    build: .
    profiles: ["dask", "cluster"]
    entrypoint: ["dask"]
    # one thread per worker process: one SWMM simulation at a time per process
    command: ["worker", "tcp://dask-scheduler:8786", "--nthreads", "1", "--no-dashboard"]
    depends_on: ["dask-scheduler"]
    networks: [dask]
    deploy:
      replicas: 2

  postgres:
    image: postgres:15
    profiles: ["cluster"]
    environment:
      POSTGRES_USER: ccmpc
      POSTGRES_DB: ccmpc
      POSTGRES_PASSWORD: ${POSTGRES_PASSWORD}
    volumes:
      - ccmpc-pg:/var/lib/postgresql/data
    healthcheck:
      test: ["CMD", "pg_isready", "-U", "ccmpc", "-d", "ccmpc"]
      interval: 5s
      timeout: 5s
      retries: 10
    restart: unless-stopped

  service-a: &instance
    build: .
    profiles: ["cluster"]
    command: ["serve", "--host", "0.0.0.0", "--port", "8000"]
    environment: &instance-env
      CCMPC_DATABASE: postgresql+psycopg://ccmpc:${POSTGRES_PASSWORD}@postgres:5432/ccmpc
      CCMPC_INSTANCE_ID: service-a
      CCMPC_LEASE_S: "30"
      CCMPC_WORKDIR: /tmp/ccmpc-work
      CCMPC_WORKERS: "2"
      CCMPC_EXECUTOR: tcp://dask-scheduler:8786
    ports:
      - "127.0.0.1:8001:8000"
    networks: [default, dask]
    depends_on:
      postgres:
        condition: service_healthy
      dask-scheduler:
        condition: service_started
    healthcheck:
      test: ["CMD", "python", "-c", "import urllib.request; urllib.request.urlopen('http://127.0.0.1:8000/api/v1/health/ready', timeout=3)"]
      interval: 30s
      timeout: 5s
      retries: 3
    restart: unless-stopped

  service-b:
    <<: *instance
    environment:
      <<: *instance-env
      CCMPC_INSTANCE_ID: service-b
    ports:
      - "127.0.0.1:8002:8000"

networks:
  default:
  # the dask scheduler's and workers' own: no way out, nothing else on it
  dask:
    internal: true

volumes:
  ccmpc-data:
  ccmpc-gateway:
  ccmpc-results:
  ccmpc-pg:
