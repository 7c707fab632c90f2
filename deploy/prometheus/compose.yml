# Prometheus inside deploy/compose.yaml: graspd is reached by its service name.
global:
  scrape_interval: 5s
  evaluation_interval: 5s

scrape_configs:
  - job_name: graspd
    metrics_path: /metrics
    static_configs:
      - targets: ["graspd:9464"]
        labels:
          service: graspd
