# graspd: a plain ClusterIP Service (any replica; warm starts hit by chance).
apiVersion: v1
kind: Service
metadata:
  name: graspd
  labels: {app.kubernetes.io/name: graspd}
spec:
  selector: {app.kubernetes.io/name: graspd}
  ports:
    - {name: grpc, port: 50051, targetPort: grpc, appProtocol: kubernetes.io/h2c}
    - {name: metrics, port: 9464, targetPort: metrics}
---
# graspd-replicas: headless, so that HAProxy (haproxy/haproxy.cfg) and client-side
# routers see each pod's address and hash grasp ids onto them.
apiVersion: v1
kind: Service
metadata:
  name: graspd-replicas
  labels: {app.kubernetes.io/name: graspd}
spec:
  clusterIP: None
  selector: {app.kubernetes.io/name: graspd}
  ports:
    - {name: grpc, port: 50051, targetPort: grpc, appProtocol: kubernetes.io/h2c}
