# SRE pods that hold terrain maps: stable names (sre-maps-0, sre-maps-1, ...) for the router's
# consistent hash, and one volume each for SRE_MAP_DIR, so a restarted pod reloads its maps.
# The container is docker/k8s/deployment.yaml's (same image, settings, probes and limits).
# replicas must equal the number of `server` lines of nginx.conf's upstreams.
apiVersion: apps/v1
kind: StatefulSet
metadata:
  name: sre-maps
  labels:
    app.kubernetes.io/name: sre-maps
    app.kubernetes.io/component: api
spec:
  serviceName: sre-maps
  replicas: 2
  podManagementPolicy: Parallel
  selector:
    matchLabels:
      app.kubernetes.io/name: sre-maps
  template:
    metadata:
      labels:
        app.kubernetes.io/name: sre-maps
        app.kubernetes.io/component: api
    spec:
      automountServiceAccountToken: false
      terminationGracePeriodSeconds: 75
      securityContext:
        runAsNonRoot: true
        runAsUser: 10001
        runAsGroup: 10001
        fsGroup: 10001
        seccompProfile:
          type: RuntimeDefault
      containers:
        - name: sre
          image: sre:0.1.0
          ports:
            - name: http
              containerPort: 8000
              protocol: TCP
          env:
            - name: SRE_WORKERS
              valueFrom:
                resourceFieldRef:
                  resource: limits.cpu
                  divisor: "1"
            - name: SRE_REQUEST_TIMEOUT_S
              value: "60"
            # Each map is written atomically after every accepted scan and reloaded at start.
            - name: SRE_MAP_DIR
              value: /var/lib/sre/maps
          resources:
            requests:
              cpu: "2"
              memory: 1536Mi
            limits:
              cpu: "2"
              memory: 3Gi
          readinessProbe:
            httpGet:
              path: /v1/ready
              port: http
            periodSeconds: 5
            failureThreshold: 2
          livenessProbe:
            httpGet:
              path: /v1/health
              port: http
            initialDelaySeconds: 10
            periodSeconds: 10
            timeoutSeconds: 5
          securityContext:
            allowPrivilegeEscalation: false
            capabilities:
              drop: ["ALL"]
          volumeMounts:
            - name: maps
              mountPath: /var/lib/sre/maps
  volumeClaimTemplates:
    - metadata:
        name: maps
      spec:
        accessModes: ["ReadWriteOnce"]
        resources:
          requests:
            storage: 1Gi
