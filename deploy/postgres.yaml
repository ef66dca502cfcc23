# A reference PostgreSQL: one pod with a persistent volume. For production,
# prefer a managed database (or an operator): drop this file from
# kustomization.yaml and put its URL into APEX_DATABASE_URL (secret.yaml).
apiVersion: v1
kind: Service
metadata:
  name: postgres
  namespace: apex
  labels:
    app.kubernetes.io/name: postgres
    app.kubernetes.io/part-of: apex
spec:
  clusterIP: None
  selector:
    app.kubernetes.io/name: postgres
  ports:
    - name: postgres
      port: 5432
      targetPort: 5432
---
apiVersion: apps/v1
kind: StatefulSet
metadata:
  name: postgres
  namespace: apex
  labels:
    app.kubernetes.io/name: postgres
    app.kubernetes.io/part-of: apex
spec:
  serviceName: postgres
  replicas: 1
  selector:
    matchLabels:
      app.kubernetes.io/name: postgres
  template:
    metadata:
      labels:
        app.kubernetes.io/name: postgres
        app.kubernetes.io/part-of: apex
    spec:
      containers:
        - name: postgres
          image: postgres:16-bookworm
          envFrom:
            - secretRef:
                name: postgres-credentials
          env:
            # A subfolder, because the volume's root holds lost+found.
            - name: PGDATA
              value: /var/lib/postgresql/data/pgdata
          ports:
            - name: postgres
              containerPort: 5432
          readinessProbe:
            exec:
              command: ["sh", "-c", "pg_isready -U \"$POSTGRES_USER\" -d \"$POSTGRES_DB\""]
            periodSeconds: 5
            timeoutSeconds: 3
          livenessProbe:
            exec:
              command: ["sh", "-c", "pg_isready -U \"$POSTGRES_USER\" -d \"$POSTGRES_DB\""]
            initialDelaySeconds: 30
            periodSeconds: 10
            timeoutSeconds: 5
          resources:
            requests:
              cpu: 500m
              memory: 512Mi
            limits:
              memory: 2Gi
          volumeMounts:
            - name: data
              mountPath: /var/lib/postgresql/data
  volumeClaimTemplates:
    - metadata:
        name: data
      spec:
        accessModes: ["ReadWriteOnce"]
        resources:
          requests:
            storage: 10Gi
