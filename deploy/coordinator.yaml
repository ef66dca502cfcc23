# The coordinators: stateless, several behind one Service, all on one
# PostgreSQL (they apply the migrations once, under an advisory lock).
apiVersion: apps/v1
kind: Deployment
metadata:
  name: apex-coordinator
  namespace: apex
  labels:
    app.kubernetes.io/name: apex-coordinator
    app.kubernetes.io/part-of: apex
spec:
  replicas: 2
  selector:
    matchLabels:
      app.kubernetes.io/name: apex-coordinator
  strategy:
    type: RollingUpdate
    rollingUpdate:
      maxUnavailable: 0
      maxSurge: 1
  template:
    metadata:
      labels:
        app.kubernetes.io/name: apex-coordinator
        app.kubernetes.io/part-of: apex
    spec:
      securityContext:
        runAsNonRoot: true
        runAsUser: 10001
        runAsGroup: 10001
      terminationGracePeriodSeconds: 30
      # One coordinator per node where there are nodes enough, so that a node
      # drain (which the PodDisruptionBudget paces) or a node failure takes
      # one of them, not both. On a one-node cluster both still schedule.
      topologySpreadConstraints:
        - maxSkew: 1
          topologyKey: kubernetes.io/hostname
          whenUnsatisfiable: DoNotSchedule
          labelSelector:
            matchLabels:
              app.kubernetes.io/name: apex-coordinator
      containers:
        - name: coordinator
          image: apex:0.1.0
          args: ["serve", "--bind", "0.0.0.0:8080", "--lease-ms", "60000", "--heartbeat-ms", "10000"]
          env:
            - name: APEX_ADMIN_TOKEN
              valueFrom:
                secretKeyRef:
                  name: apex-secrets
                  key: APEX_ADMIN_TOKEN
            - name: APEX_WORKER_TOKEN
              valueFrom:
                secretKeyRef:
                  name: apex-secrets
                  key: APEX_WORKER_TOKEN
            - name: APEX_DATABASE_URL
              valueFrom:
                secretKeyRef:
                  name: apex-secrets
                  key: APEX_DATABASE_URL
            # Optional: with it, /metrics needs `Authorization: Bearer <it>`
            # (set the same token in Prometheus' scrape config).
            - name: APEX_METRICS_TOKEN
              valueFrom:
                secretKeyRef:
                  name: apex-secrets
                  key: APEX_METRICS_TOKEN
                  optional: true
            - name: RUST_LOG
              valueFrom:
                configMapKeyRef:
                  name: apex-config
                  key: RUST_LOG
          ports:
            - name: http
              containerPort: 8080
              protocol: TCP
          # The coordinator listens at once and retries the database with
          # backoff; /readyz turns 200 once it is connected and migrated. Up
          # to 5 minutes for that before the kubelet restarts the pod; the
          # other probes start after it.
          startupProbe:
            httpGet:
              path: /readyz
              port: http
            periodSeconds: 5
            timeoutSeconds: 3
            failureThreshold: 60
          # /readyz answers 200 only while the database answers: a coordinator
          # that lost it leaves the Service's endpoints.
          readinessProbe:
            httpGet:
              path: /readyz
              port: http
            periodSeconds: 5
            timeoutSeconds: 3
            failureThreshold: 3
          # /healthz: the process serves HTTP at all.
          livenessProbe:
            httpGet:
              path: /healthz
              port: http
            periodSeconds: 10
            timeoutSeconds: 3
            failureThreshold: 3
          resources:
            requests:
              cpu: 250m
              memory: 128Mi
            limits:
              cpu: "1"
              memory: 512Mi
          securityContext:
            allowPrivilegeEscalation: false
            readOnlyRootFilesystem: true
            capabilities:
              drop: ["ALL"]
---
apiVersion: v1
kind: Service
metadata:
  name: apex-coordinator
  namespace: apex
  labels:
    app.kubernetes.io/name: apex-coordinator
    app.kubernetes.io/part-of: apex
spec:
  selector:
    app.kubernetes.io/name: apex-coordinator
  ports:
    - name: http
      port: 8080
      targetPort: 8080
      protocol: TCP
---
# Keep one coordinator up through node drains.
apiVersion: policy/v1
kind: PodDisruptionBudget
metadata:
  name: apex-coordinator
  namespace: apex
spec:
  minAvailable: 1
  selector:
    matchLabels:
      app.kubernetes.io/name: apex-coordinator
