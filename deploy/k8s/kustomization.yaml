# kubectl apply -k deploy/k8s   (build the image first: deploy/build-image.sh)
# With the Prometheus Operator, add podmonitor.yaml to resources.
apiVersion: kustomize.config.k8s.io/v1beta1
kind: Kustomization
resources:
  - deployment.yaml
  - service.yaml
  - hpa.yaml
  - pdb.yaml
  - envoy/deployment.yaml
configMapGenerator:
  - name: graspd-envoy
    files: [envoy.yaml=envoy/envoy.yaml]
