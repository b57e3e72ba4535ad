# What clients call: analyses (least connections) and maps (consistent hash on the map id).
apiVersion: v1
kind: Service
metadata:
  name: sre-maps-router
  labels:
    app.kubernetes.io/name: sre-maps-router
spec:
  type: ClusterIP
  selector:
    app.kubernetes.io/name: sre-maps-router
  ports:
    - name: http
      port: 80
      targetPort: http
      protocol: TCP
