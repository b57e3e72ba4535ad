# Scale on CPU: an analysis is CPU-bound and each pod runs one per CPU of its limit.
apiVersion: autoscaling/v2
kind: HorizontalPodAutoscaler
metadata:
  name: sre
  labels:
    app.kubernetes.io/name: sre
spec:
  scaleTargetRef:
    apiVersion: apps/v1
    kind: Deployment
    name: sre
  minReplicas: 2
  maxReplicas: 10
  metrics:
    - type: Resource
      resource:
        name: cpu
        target:
          type: Utilization
          averageUtilization: 70
  behavior:
    scaleUp:
      stabilizationWindowSeconds: 30
      policies:
        - type: Pods
          value: 2
          periodSeconds: 30
    scaleDown:
      stabilizationWindowSeconds: 300
      policies:
        - type: Pods
          value: 1
          periodSeconds: 60
