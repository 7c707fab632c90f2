# graspd replicas: one pod per 2 cores, gRPC health probes, drain on stop.
apiVersion: apps/v1
kind: Deployment
metadata:
  name: graspd
  labels: {app.kubernetes.io/name: graspd}
spec:
  replicas: 3
  selector:
    matchLabels: {app.kubernetes.io/name: graspd}
  strategy:
    type: RollingUpdate
    # Replace one replica at a time: each takes its warm starts with it.
    rollingUpdate: {maxSurge: 1, maxUnavailable: 0}
  template:
    metadata:
      labels: {app.kubernetes.io/name: graspd}
      annotations:
        prometheus.io/scrape: "true"
        prometheus.io/port: "9464"
        prometheus.io/path: /metrics
    spec:
      # preStop (5 s) + graspd's drain (GRASPD_DRAIN_TIMEOUT, 10 s) + exit
      # (about 2 s) must fit, or the kubelet kills calls still in flight.
      terminationGracePeriodSeconds: 20
      securityContext:
        runAsNonRoot: true
        runAsUser: 10001
        runAsGroup: 10001
        seccompProfile: {type: RuntimeDefault}
      containers:
        - name: graspd
          image: localhost/graspd:latest
          imagePullPolicy: IfNotPresent
          ports:
            - {name: grpc, containerPort: 50051, protocol: TCP}
            - {name: metrics, containerPort: 9464, protocol: TCP}
          env:
            - {name: GRASPD_LISTEN, value: "0.0.0.0:50051"}
            - {name: GRASPD_METRICS_LISTEN, value: "0.0.0.0:9464"}
            # As many solver threads as the CPU limit (not the node's cores).
            - {name: GRASPD_WORKERS, value: "2"}
            - {name: GRASPD_DRAIN_TIMEOUT, value: "10"}
            - {name: GRASPD_LOG_JSON, value: "true"}
            # gRPC's buffers within a quarter of the 256Mi limit: a flood of
            # unfinished messages on many streams took RSS to ~4x the quota
            # before gRPC cut their connections (docs/hardening.md).
            - {name: GRASPD_GRPC_MEMORY_BYTES, value: "67108864"}
          resources:
            requests: {cpu: "2", memory: 128Mi}
            limits: {cpu: "2", memory: 256Mi}
          # Native gRPC probes (Kubernetes >= 1.24) on grpc.health.v1.Health:
          # graspd answers NOT_SERVING as soon as it starts draining.
          startupProbe:
            grpc: {port: 50051}
            periodSeconds: 1
            failureThreshold: 30
          readinessProbe:
            grpc: {port: 50051}
            periodSeconds: 5
            failureThreshold: 1
          livenessProbe:
            grpc: {port: 50051}
            periodSeconds: 10
            failureThreshold: 3
            timeoutSeconds: 2
          lifecycle:
            # Keep serving while the endpoint is removed from Services and
            # proxies, then SIGTERM starts graspd's drain.
            preStop:
              exec: {command: ["/bin/sleep", "5"]}
          securityContext:
            allowPrivilegeEscalation: false
            readOnlyRootFilesystem: true
            capabilities: {drop: [ALL]}
