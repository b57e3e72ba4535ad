apiVersion: policy/v1
kind: PodDisruptionBudget
metadata:
  name: sre
  labels:
    app.kubernetes.io/name: sre
spec:
  minAvailable: 1
  selector:
    matchLabels:
      app.kubernetes.io/name: sre
