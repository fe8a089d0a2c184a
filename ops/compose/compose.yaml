# A small utm deployment: PostgreSQL, two routers in a mesh (TLS, mutual TLS, ACL from the registry),
# the monitor and the API as clients of both routers, Prometheus. docs/deployment.md explains it.
#   docker compose -f ops/compose/compose.yaml up --build
# The first start creates the bus (CA, each router's own credential, the service credential) in the `bus`
# volume; issue
# operator credentials with
#   docker compose -f ops/compose/compose.yaml run --rm init bus issue /bus --role operator --operator acme --out /bus/out/acme
name: utm

x-utm: &utm
  build:
    context: ../..
    dockerfile: ops/compose/Dockerfile
  image: utm:local
  restart: unless-stopped
  environment: &env
    UTM_DATABASE_URL: postgresql+psycopg://utm:utm@postgres:5432/utm
    UTM_AIRSPACE: zrh
    UTM_ZENOH_MODE: client
    # Both routers: a client fails over to the other when it loses its router.
    UTM_ZENOH_CONNECT: '["tls/router-1:7447","tls/router-2:7447"]'
    UTM_BUS_CREDENTIAL: /bus/service
  volumes:
    - bus:/bus

services:
  postgres:
    image: postgres:16
    restart: unless-stopped
    environment:
      POSTGRES_USER: utm
      POSTGRES_PASSWORD: utm
      POSTGRES_DB: utm
    volumes:
      - pgdata:/var/lib/postgresql/data
    healthcheck:
      test: ["CMD", "pg_isready", "-U", "utm"]
      interval: 2s
      retries: 30

  # Once: migrate the registry; on the first start create the bus, each router's own credential (its
  # name, revocable alone: docs/bus.md "Router credentials") and link the service credential to /bus/service.
  init:
    <<: *utm
    restart: "no"
    entrypoint: ["sh", "-c"]
    command:
      - >-
        utm db upgrade &&
        if [ ! -f /bus/bus.json ]; then
        utm bus init /bus --host router-1 --host router-2 --host localhost &&
        utm bus issue /bus --role router --host router-1 --host localhost --out /bus/router-1 &&
        utm bus issue /bus --role router --host router-2 --host localhost --out /bus/router-2 &&
        ln -sfn "$$(ls -d /bus/credentials/service.* | head -n 1)" /bus/service; fi
    depends_on:
      postgres:
        condition: service_healthy

  router-1:
    <<: *utm
    command: [router, --bus, /bus, --credential, /bus/router-1,
              --registry, "postgresql+psycopg://utm:utm@postgres:5432/utm",
              --listen, "tls/0.0.0.0:7447", --connect, "tls/router-2:7447"]
    ports: ["7447:7447"]
    depends_on:
      init:
        condition: service_completed_successfully

  router-2:
    <<: *utm
    command: [router, --bus, /bus, --credential, /bus/router-2,
              --registry, "postgresql+psycopg://utm:utm@postgres:5432/utm",
              --listen, "tls/0.0.0.0:7447", --connect, "tls/router-1:7447"]
    ports: ["7448:7447"]
    depends_on:
      init:
        condition: service_completed_successfully

  monitor:
    <<: *utm
    command: [monitor, --metrics-port, "9464", --metrics-host, "0.0.0.0"]
    depends_on:
      init:
        condition: service_completed_successfully

  api:
    <<: *utm
    command: [serve, --host, "0.0.0.0", --port, "8000"]
    environment:
      <<: *env
      UTM_MONITOR_ENABLED: "false"  # the monitor service evaluates; one evaluator per airspace
    ports: ["8000:8000"]
    depends_on:
      init:
        condition: service_completed_successfully

  prometheus:
    image: prom/prometheus:v2.53.0
    restart: unless-stopped
    volumes:
      - ../prometheus/prometheus.yml:/etc/prometheus/prometheus.yml:ro
    ports: ["9090:9090"]

volumes:
  bus:
  pgdata:
