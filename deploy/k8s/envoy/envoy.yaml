# Envoy in front of the graspd replicas: every call carrying the grasp id in
# `x-grasp-id` (graspctl, graspclient and the Node.js example send it) goes to
# the replica the id hashes to on a ring, so that replica's warm-start cache
# holds the id's last solution. When a replica is lost only its share of the
# ring (about 1/N of the ids) moves, and those ids pay one cold start each.
admin:
  address: {socket_address: {address: 127.0.0.1, port_value: 9901}}
static_resources:
  listeners:
    - name: grpc
      address: {socket_address: {address: 0.0.0.0, port_value: 50051}}
      filter_chains:
        - filters:
            - name: envoy.filters.network.http_connection_manager
              typed_config:
                "@type": type.googleapis.com/envoy.extensions.filters.network.http_connection_manager.v3.HttpConnectionManager
                stat_prefix: graspd
                codec_type: AUTO
                route_config:
                  name: graspd
                  virtual_hosts:
                    - name: graspd
                      domains: ["*"]
                      routes:
                        - match: {prefix: /grasp.v1.GraspForceOptimizer/}
                          route:
                            cluster: graspd
                            # StreamIterations may run long; the client's
                            # deadline (grpc-timeout) bounds each call.
                            timeout: 0s
                            hash_policy:
                              - header: {header_name: x-grasp-id}
                            # Solve is idempotent (a warm start changes the
                            # path, not the answer): retry on a lost replica.
                            retry_policy:
                              retry_on: unavailable,reset,connect-failure
                              num_retries: 2
                        - match: {prefix: /}
                          route: {cluster: graspd}
                http_filters:
                  - name: envoy.filters.http.router
                    typed_config:
                      "@type": type.googleapis.com/envoy.extensions.filters.http.router.v3.Router
  clusters:
    - name: graspd
      # The headless Service resolves to every ready pod's address.
      type: STRICT_DNS
      dns_lookup_family: V4_ONLY
      dns_refresh_rate: 5s
      lb_policy: RING_HASH
      ring_hash_lb_config: {minimum_ring_size: 1024, hash_function: XX_HASH}
      typed_extension_protocol_options:
        envoy.extensions.upstreams.http.v3.HttpProtocolOptions:
          "@type": type.googleapis.com/envoy.extensions.upstreams.http.v3.HttpProtocolOptions
          explicit_http_config: {http2_protocol_options: {}}
      load_assignment:
        cluster_name: graspd
        endpoints:
          - lb_endpoints:
              - endpoint:
                  address:
                    socket_address: {address: graspd-replicas, port_value: 50051}
      # grpc.health.v1: a draining replica (NOT_SERVING) leaves the ring.
      health_checks:
        - timeout: 1s
          interval: 2s
          unhealthy_threshold: 1
          healthy_threshold: 2
          grpc_health_check: {}
