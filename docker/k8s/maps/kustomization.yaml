# Terrain maps on Kubernetes: kubectl apply -k docker/k8s/maps
# A map lives in the memory of the pod that created it (and in its SRE_MAP_DIR volume), so
# every request of one map must reach that pod: a StatefulSet (stable pod names, one volume
# per pod) behind an nginx router that hashes on the map id (nginx.conf, the same rules as
# docker/nginx-lb.conf, which docker/test runs). Use it instead of docker/k8s (whose
# Deployment spreads requests over pods: fine for analyses, a 404 for a map on another pod).
# The router's upstream lists one server per replica: change both together (docker/README.md).
apiVersion: kustomize.config.k8s.io/v1beta1
kind: Kustomization
resources:
  - statefulset.yaml
  - headless-service.yaml
  - router-deployment.yaml
  - router-service.yaml
configMapGenerator:
  - name: sre-maps-router
    files:
      - nginx.conf
images:
  - name: sre
    newTag: 0.1.0
