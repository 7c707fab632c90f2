# Prometheus scraping graspd's /metrics (graspd --metrics-listen, default
# 127.0.0.1:9464). Run: prometheus --config.file=deploy/prometheus/prometheus.yml
global:
  scrape_interval: 5s
  evaluation_interval: 5s

scrape_configs:
  - job_name: graspd
    metrics_path: /metrics
    static_configs:
      - targets: ["127.0.0.1:9464"]
        labels:
          service: graspd
