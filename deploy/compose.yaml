# graspd with Prometheus scraping it. Grafana with the graspd dashboard is in
# compose.grafana.yaml (its image comes from a registry):
#   podman-compose -f deploy/compose.yaml -f deploy/compose.grafana.yaml up -d
#
# Without a registry: bash deploy/build-image.sh --with-prometheus, then
#   CONTAINERS_CONF=deploy/container/containers.conf podman-compose -f deploy/compose.yaml up -d
# gRPC on 127.0.0.1:50051, metrics on :9464, Prometheus on :9090
# (GRASPD_PORT, GRASPD_METRICS_PORT, PROMETHEUS_PORT change them).
name: graspd
services:
  graspd:
    image: localhost/graspd:latest
    build: {context: .., dockerfile: deploy/Containerfile}
    ports:
      - "127.0.0.1:${GRASPD_PORT:-50051}:50051"
      - "127.0.0.1:${GRASPD_METRICS_PORT:-9464}:9464"
    environment:
      GRASPD_WORKERS: "2"
    cpus: 2
    mem_limit: 256m
    # graspd drains calls in flight for up to 10 s (GRASPD_DRAIN_TIMEOUT).
    stop_grace_period: 15s
    restart: unless-stopped

  prometheus:
    image: localhost/graspd-prometheus:latest
    build: {context: .., dockerfile: deploy/prometheus/Containerfile}
    volumes:
      - ./prometheus/compose.yml:/etc/prometheus/prometheus.yml:ro
    ports:
      - "127.0.0.1:${PROMETHEUS_PORT:-9090}:9090"
    depends_on: [graspd]
    restart: unless-stopped

