# Prometheus inside deploy/compose.yaml: the replicas and the proxy are
# reached by their service names.
global:
  scrape_interval: 5s
  evaluation_interval: 5s

scrape_configs:
  - job_name: graspd
    metrics_path: /metrics
    static_configs:
      - targets: ["graspd-1:9464", "graspd-2:9464", "graspd-3:9464"]
        labels:
          service: graspd
  - job_name: haproxy
    metrics_path: /metrics
    static_configs:
      - targets: ["proxy:8404"]
        labels:
          service: graspd-proxy
