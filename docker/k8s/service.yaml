apiVersion: v1
kind: Service
metadata:
  name: sre
  labels:
    app.kubernetes.io/name: sre
spec:
  type: ClusterIP
  selector:
    app.kubernetes.io/name: sre
  ports:
    - name: http
      port: 80
      targetPort: http
      protocol: TCP
