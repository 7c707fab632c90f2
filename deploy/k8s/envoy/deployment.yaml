# graspd-affinity: Envoy routing each grasp id to one graspd replica
# (config in envoy.yaml, mounted from the generated ConfigMap).
apiVersion: apps/v1
kind: Deployment
metadata:
  name: graspd-envoy
  labels: {app.kubernetes.io/name: graspd-envoy}
spec:
  replicas: 2
  selector:
    matchLabels: {app.kubernetes.io/name: graspd-envoy}
  template:
    metadata:
      labels: {app.kubernetes.io/name: graspd-envoy}
    spec:
      containers:
        - name: envoy
          image: docker.io/envoyproxy/envoy:v1.31-latest
          args: ["-c", "/etc/envoy/envoy.yaml"]
          ports:
            - {name: grpc, containerPort: 50051, protocol: TCP}
          resources:
            requests: {cpu: 500m, memory: 64Mi}
            limits: {cpu: "1", memory: 128Mi}
          readinessProbe:
            tcpSocket: {port: grpc}
            periodSeconds: 5
          volumeMounts:
            - {name: config, mountPath: /etc/envoy, readOnly: true}
      volumes:
        - name: config
          configMap: {name: graspd-envoy}
---
# Planners call graspd-affinity:50051 (with x-grasp-id) to keep warm starts.
apiVersion: v1
kind: Service
metadata:
  name: graspd-affinity
  labels: {app.kubernetes.io/name: graspd-envoy}
spec:
  selector: {app.kubernetes.io/name: graspd-envoy}
  ports:
    - {name: grpc, port: 50051, targetPort: grpc, appProtocol: kubernetes.io/h2c}
