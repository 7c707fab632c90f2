# For the Prometheus Operator (CRD monitoring.coreos.com/v1); clusters with a
# plain Prometheus use the pod's prometheus.io/* annotations instead.
apiVersion: monitoring.coreos.com/v1
kind: PodMonitor
metadata:
  name: graspd
  labels: {app.kubernetes.io/name: graspd}
spec:
  selector:
    matchLabels: {app.kubernetes.io/name: graspd}
  podMetricsEndpoints:
    - {port: metrics, path: /metrics, interval: 15s}
