# Loads deploy/grafana/graspd-dashboard.json (mounted at /var/lib/grafana/dashboards).
apiVersion: 1
providers:
  - name: graspd
    type: file
    options:
      path: /var/lib/grafana/dashboards
