# Stable DNS names for the StatefulSet's pods (sre-maps-0.sre-maps..., sre-maps-1.sre-maps...),
# which the router's upstream names. Not for clients: they use the sre-maps-router Service.
apiVersion: v1
kind: Service
metadata:
  name: sre-maps
  labels:
    app.kubernetes.io/name: sre-maps
spec:
  clusterIP: None
  publishNotReadyAddresses: false
  selector:
    app.kubernetes.io/name: sre-maps
  ports:
    - name: http
      port: 8000
      targetPort: http
      protocol: TCP
