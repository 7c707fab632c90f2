# Three graspd replicas behind HAProxy (affinity on the grasp id), with
# Prometheus scraping the replicas and the proxy. Grafana with the graspd
# dashboard is in compose.grafana.yaml (its image comes from a registry):
#   podman-compose -f deploy/compose.yaml -f deploy/compose.grafana.yaml up -d
#
# Without a registry: bash deploy/build-image.sh --with-prometheus, then
#   CONTAINERS_CONF=deploy/container/containers.conf podman-compose -f deploy/compose.yaml up -d
# gRPC through the proxy on 127.0.0.1:50051, the proxy's stats page and
# metrics on :8404 (/stats, /metrics), Prometheus on :9090 (GRASPD_PORT,
# HAPROXY_STATS_PORT, PROMETHEUS_PORT change them). The replicas' own ports
# stay inside the compose network.
name: graspd
x-graspd: &graspd
  image: localhost/graspd:latest
  build: {context: .., dockerfile: deploy/Containerfile}
  environment:
    GRASPD_WORKERS: "2"
    # gRPC's buffers within a quarter of mem_limit (docs/hardening.md).
    GRASPD_GRPC_MEMORY_BYTES: "67108864"
  cpus: 2
  mem_limit: 256m
  # graspd drains calls in flight for up to 10 s (GRASPD_DRAIN_TIMEOUT).
  stop_grace_period: 15s
  restart: unless-stopped

services:
  graspd-1: *graspd
  graspd-2: *graspd
  graspd-3: *graspd

  # deploy/haproxy/haproxy.cfg: hashes x-grasp-id onto graspd-1..3, checks
  # them with the gRPC health protocol.
  proxy:
    image: localhost/graspd-haproxy:latest
    build: {context: haproxy, dockerfile: Containerfile}
    volumes:
      - ./haproxy/haproxy.cfg:/etc/haproxy/haproxy.cfg:ro
    ports:
      - "127.0.0.1:${GRASPD_PORT:-50051}:50051"
      - "127.0.0.1:${HAPROXY_STATS_PORT:-8404}:8404"
    depends_on: [graspd-1, graspd-2, graspd-3]
    stop_grace_period: 35s
    restart: unless-stopped

  prometheus:
    image: localhost/graspd-prometheus:latest
    build: {context: .., dockerfile: deploy/prometheus/Containerfile}
    volumes:
      - ./prometheus/compose.yml:/etc/prometheus/prometheus.yml:ro
    ports:
      - "127.0.0.1:${PROMETHEUS_PORT:-9090}:9090"
    depends_on: [graspd-1, graspd-2, graspd-3, proxy]
    restart: unless-stopped
