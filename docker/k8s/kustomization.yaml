# kubectl apply -k docker/k8s     (set the image: kustomize edit set image sre=REGISTRY/sre:TAG)
apiVersion: kustomize.config.k8s.io/v1beta1
kind: Kustomization
resources:
  - deployment.yaml
  - service.yaml
  - hpa.yaml
  - pdb.yaml
images:
  - name: sre
    newTag: 0.1.0
