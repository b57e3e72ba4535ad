# SRE service: stateless per request, so it scales horizontally behind the Service below.
# Terrain maps (/v1/maps) live in one pod each: for them use docker/k8s/maps (StatefulSet + router).
# Image: build with docker/Dockerfile and push it where the cluster can pull it; set the
# reference here or with `kustomize edit set image sre=REGISTRY/sre:TAG` (kustomization.yaml).
apiVersion: apps/v1
kind: Deployment
metadata:
  name: sre
  labels:
    app.kubernetes.io/name: sre
    app.kubernetes.io/component: api
spec:
  replicas: 2
  revisionHistoryLimit: 5
  selector:
    matchLabels:
      app.kubernetes.io/name: sre
  strategy:
    type: RollingUpdate
    rollingUpdate:
      maxUnavailable: 0
      maxSurge: 1
  template:
    metadata:
      labels:
        app.kubernetes.io/name: sre
        app.kubernetes.io/component: api
      annotations:
        prometheus.io/scrape: "true"
        prometheus.io/port: "8000"
        prometheus.io/path: /metrics
    spec:
      automountServiceAccountToken: false
      # SIGTERM -> /v1/ready turns 503, uvicorn stops accepting, finishes what runs (at most
      # SRE_REQUEST_TIMEOUT_S + 5 s) and exits 0; the preStop pause lets endpoints update first.
      terminationGracePeriodSeconds: 75
      securityContext:
        runAsNonRoot: true
        runAsUser: 10001
        runAsGroup: 10001
        seccompProfile:
          type: RuntimeDefault
      topologySpreadConstraints:
        - maxSkew: 1
          topologyKey: kubernetes.io/hostname
          whenUnsatisfiable: ScheduleAnyway
          labelSelector:
            matchLabels:
              app.kubernetes.io/name: sre
      containers:
        - name: sre
          image: sre:0.1.0
          imagePullPolicy: IfNotPresent
          ports:
            - name: http
              containerPort: 8000
              protocol: TCP
          env:
            # One analysis per CPU of the limit (the pool is the parallelism; service/README.md).
            - name: SRE_WORKERS
              valueFrom:
                resourceFieldRef:
                  resource: limits.cpu
                  divisor: "1"
            # SRE_QUEUE_SIZE: unset = one waiting request per two workers (bounded latency under overload).
            - name: SRE_REQUEST_TIMEOUT_S
              value: "60"
            - name: SRE_LOG_LEVEL
              value: info
            # Auth: uncomment and create the Secret (kubectl create secret generic sre-auth --from-literal=tokens=...).
            # - name: SRE_AUTH_TOKENS
            #   valueFrom:
            #     secretKeyRef: {name: sre-auth, key: tokens}
          resources:
            # CPU request = limit: the HPA's utilisation is of the request, and a busy pod uses
            # all its workers' CPUs. Memory: ~170 MB per idle worker plus the scans in flight.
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
            initialDelaySeconds: 3
            periodSeconds: 5
            timeoutSeconds: 3
            failureThreshold: 2
          livenessProbe:
            httpGet:
              path: /v1/health
              port: http
            initialDelaySeconds: 10
            periodSeconds: 10
            timeoutSeconds: 5
            failureThreshold: 3
          lifecycle:
            preStop:
              exec:
                command: ["python", "-c", "import time; time.sleep(5)"]
          securityContext:
            allowPrivilegeEscalation: false
            capabilities:
              drop: ["ALL"]
            # numba's cache (NUMBA_CACHE_DIR=/home/sre/.cache/numba, compiled at build time) must
            # stay writable for numba to load it, so the root filesystem is not read-only.
            readOnlyRootFilesystem: false
