# nginx routing to the StatefulSet's pods (nginx.conf, mounted from the generated ConfigMap).
# Stateless: any number of router replicas route a map id to the same pod (the hash depends
# only on the id and the upstream list). nginx >= 1.27.3 re-resolves the pods' names (the
# `resolve` parameter), so a restarted pod with a new address is found again.
apiVersion: apps/v1
kind: Deployment
metadata:
  name: sre-maps-router
  labels:
    app.kubernetes.io/name: sre-maps-router
spec:
  replicas: 2
  selector:
    matchLabels:
      app.kubernetes.io/name: sre-maps-router
  template:
    metadata:
      labels:
        app.kubernetes.io/name: sre-maps-router
    spec:
      automountServiceAccountToken: false
      securityContext:
        runAsNonRoot: true
        runAsUser: 101
        runAsGroup: 101
        seccompProfile:
          type: RuntimeDefault
      containers:
        - name: nginx
          image: nginxinc/nginx-unprivileged:1.28-alpine
          ports:
            - name: http
              containerPort: 8080
              protocol: TCP
          readinessProbe:
            httpGet:
              path: /router-health
              port: http
            periodSeconds: 5
          livenessProbe:
            httpGet:
              path: /router-health
              port: http
            periodSeconds: 10
          resources:
            requests:
              cpu: 100m
              memory: 64Mi
            limits:
              cpu: "1"
              memory: 128Mi
          securityContext:
            allowPrivilegeEscalation: false
            readOnlyRootFilesystem: true
            capabilities:
              drop: ["ALL"]
          volumeMounts:
            - name: config
              mountPath: /etc/nginx/nginx.conf
              subPath: nginx.conf
              readOnly: true
            - name: tmp
              mountPath: /tmp
      volumes:
        - name: config
          configMap:
            name: sre-maps-router
        - name: tmp
          emptyDir: {}
