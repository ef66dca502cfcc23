# The workers: no ports, no state; they pull leases from the coordinators'
# Service. The replica count is KEDA's (keda-scaledobject.yaml); this is the
# count without KEDA.
apiVersion: apps/v1
kind: Deployment
metadata:
  name: apex-worker
  namespace: apex
  labels:
    app.kubernetes.io/name: apex-worker
    app.kubernetes.io/part-of: apex
spec:
  replicas: 1
  selector:
    matchLabels:
      app.kubernetes.io/name: apex-worker
  template:
    metadata:
      labels:
        app.kubernetes.io/name: apex-worker
        app.kubernetes.io/part-of: apex
    spec:
      securityContext:
        runAsNonRoot: true
        runAsUser: 10001
        runAsGroup: 10001
      # Longer than --grace-s: the batch in hand is finished and reported (or
      # released) before the pod goes.
      terminationGracePeriodSeconds: 30
      containers:
        - name: worker
          image: apex:0.1.0
          # One evaluation thread per requested core.
          args: ["worker", "--threads", "2", "--grace-s", "20", "--alive-file", "/run/apex/alive"]
          env:
            - name: APEX_URL
              valueFrom:
                configMapKeyRef:
                  name: apex-config
                  key: APEX_URL
            - name: APEX_TOKEN
              valueFrom:
                secretKeyRef:
                  name: apex-secrets
                  key: APEX_WORKER_TOKEN
            - name: RUST_LOG
              valueFrom:
                configMapKeyRef:
                  name: apex-config
                  key: RUST_LOG
          # No HTTP port to ask: the worker rewrites --alive-file with the
          # Unix time each time its loop turns (lease requests, retries, and
          # heartbeats while it evaluates). Older than 120 s: stuck, restart.
          livenessProbe:
            exec:
              command: ["sh", "-c", "test $(( $(date +%s) - $(cat /run/apex/alive) )) -lt 120"]
            initialDelaySeconds: 10
            periodSeconds: 30
            timeoutSeconds: 5
            failureThreshold: 3
          volumeMounts:
            - name: run
              mountPath: /run/apex
          resources:
            requests:
              cpu: "2"
              memory: 256Mi
            limits:
              cpu: "2"
              memory: 1Gi
          securityContext:
            allowPrivilegeEscalation: false
            readOnlyRootFilesystem: true
            capabilities:
              drop: ["ALL"]
      volumes:
        # The root filesystem is read-only: the alive file lives here.
        - name: run
          emptyDir:
            medium: Memory
            sizeLimit: 1Mi
