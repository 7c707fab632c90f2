# kubectl apply -k deploy/k8s   (build the images first: deploy/build-image.sh)
# With the Prometheus Operator, add podmonitor.yaml to resources.
apiVersion: kustomize.config.k8s.io/v1beta1
kind: Kustomization
resources:
  - deployment.yaml
  - service.yaml
  - hpa.yaml
  - pdb.yaml
  - haproxy/deployment.yaml
configMapGenerator:
  - name: graspd-haproxy
    files: [haproxy.cfg=haproxy/haproxy.cfg]
