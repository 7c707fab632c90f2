# Adds Grafana, provisioned with deploy/grafana/graspd-dashboard.json and the
# compose Prometheus as its data source, on http://127.0.0.1:3000:
#   podman-compose -f deploy/compose.yaml -f deploy/compose.grafana.yaml up -d
# (needs a registry for grafana/grafana; everything else builds offline).
services:
  grafana:
    image: docker.io/grafana/grafana:11.2.0
    volumes:
      - ./grafana/provisioning:/etc/grafana/provisioning:ro
      - ./grafana/graspd-dashboard.json:/var/lib/grafana/dashboards/graspd-dashboard.json:ro
    ports:
      - "127.0.0.1:${GRAFANA_PORT:-3000}:3000"
    depends_on: [prometheus]
