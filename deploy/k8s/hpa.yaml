# Scale on CPU: the optimizer is CPU-bound and a 2-core replica saturates
# near full CPU (docs/load-test.md).
apiVersion: autoscaling/v2
kind: HorizontalPodAutoscaler
metadata:
  name: graspd
  labels: {app.kubernetes.io/name: graspd}
spec:
  scaleTargetRef: {apiVersion: apps/v1, kind: Deployment, name: graspd}
  minReplicas: 2
  maxReplicas: 10
  metrics:
    - type: Resource
      resource:
        name: cpu
        target: {type: Utilization, averageUtilization: 70}
  behavior:
    # Scaling in moves grasp ids (and loses their warm starts): do it slowly.
    scaleDown:
      stabilizationWindowSeconds: 300
      policies: [{type: Pods, value: 1, periodSeconds: 60}]
    scaleUp:
      stabilizationWindowSeconds: 0
      policies: [{type: Percent, value: 100, periodSeconds: 30}]
