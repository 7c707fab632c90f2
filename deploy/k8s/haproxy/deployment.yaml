# graspd-affinity: HAProxy routing each grasp id to one graspd replica
# (config in haproxy.cfg, mounted from the generated ConfigMap graspd-haproxy;
# image from deploy/build-image.sh, Debian's haproxy package).
apiVersion: apps/v1
kind: Deployment
metadata:
  name: graspd-haproxy
  labels: {app.kubernetes.io/name: graspd-haproxy}
spec:
  replicas: 2
  selector:
    matchLabels: {app.kubernetes.io/name: graspd-haproxy}
  template:
    metadata:
      labels: {app.kubernetes.io/name: graspd-haproxy}
      annotations:
        prometheus.io/scrape: "true"
        prometheus.io/port: "8404"
        prometheus.io/path: /metrics
    spec:
      # The image's stop signal (SIGUSR1) lets calls in flight finish, for
      # up to hard-stop-after (30 s).
      terminationGracePeriodSeconds: 35
      securityContext:
        runAsNonRoot: true
        runAsUser: 10001
        runAsGroup: 10001
        seccompProfile: {type: RuntimeDefault}
      containers:
        - name: haproxy
          image: localhost/graspd-haproxy:latest
          imagePullPolicy: IfNotPresent
          args: ["-f", "/etc/haproxy/haproxy.cfg"]
          env:
            - name: POD_NAMESPACE
              valueFrom: {fieldRef: {fieldPath: metadata.namespace}}
          ports:
            - {name: grpc, containerPort: 50051, protocol: TCP}
            - {name: stats, containerPort: 8404, protocol: TCP}
          resources:
            requests: {cpu: 500m, memory: 64Mi}
            limits: {cpu: "1", memory: 128Mi}
          # Ready once at least one graspd replica passes the gRPC health
          # check (monitor-uri /ready in haproxy.cfg).
          readinessProbe:
            httpGet: {path: /ready, port: stats}
            periodSeconds: 5
          livenessProbe:
            tcpSocket: {port: grpc}
            periodSeconds: 10
          lifecycle:
            # Keep serving while the endpoint leaves the Service.
            preStop:
              exec: {command: ["/bin/sleep", "5"]}
          securityContext:
            allowPrivilegeEscalation: false
            readOnlyRootFilesystem: true
            capabilities: {drop: [ALL]}
          volumeMounts:
            - {name: config, mountPath: /etc/haproxy, readOnly: true}
            - {name: tmp, mountPath: /tmp}
      volumes:
        - name: config
          configMap: {name: graspd-haproxy}
        - name: tmp
          emptyDir: {medium: Memory, sizeLimit: 1Mi}
---
# Planners call graspd-affinity:50051 (with x-grasp-id) to keep warm starts.
apiVersion: v1
kind: Service
metadata:
  name: graspd-affinity
  labels: {app.kubernetes.io/name: graspd-haproxy}
spec:
  selector: {app.kubernetes.io/name: graspd-haproxy}
  ports:
    - {name: grpc, port: 50051, targetPort: grpc, appProtocol: kubernetes.io/h2c}
