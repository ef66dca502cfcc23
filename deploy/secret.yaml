# EXAMPLE VALUES — REPLACE EVERY ONE before applying (or create the Secrets
# with `kubectl create secret generic …` / your secret manager and drop this
# file from kustomization.yaml). Never commit real values.
apiVersion: v1
kind: Secret
metadata:
  name: apex-secrets
  namespace: apex
  labels:
    app.kubernetes.io/part-of: apex
type: Opaque
stringData:
  # The coordinators' admin token (creates teams' tokens).
  APEX_ADMIN_TOKEN: REPLACE-ME-admin-token
  # The fleet-wide worker token: the coordinators accept it, the workers present it.
  APEX_WORKER_TOKEN: REPLACE-ME-worker-token
  # The coordinators' database, also polled by KEDA (keda-scaledobject.yaml).
  # The full Service name, because KEDA connects from its own namespace. For an
  # external managed database put its URL here (add ?sslmode=require if needed).
  APEX_DATABASE_URL: postgres://apex:REPLACE-ME-db-password@postgres.apex.svc.cluster.local:5432/apex
---
# The reference PostgreSQL's own credentials (postgres.yaml); the password
# must be the one in APEX_DATABASE_URL above.
apiVersion: v1
kind: Secret
metadata:
  name: postgres-credentials
  namespace: apex
  labels:
    app.kubernetes.io/part-of: apex
type: Opaque
stringData:
  POSTGRES_USER: apex
  POSTGRES_DB: apex
  POSTGRES_PASSWORD: REPLACE-ME-db-password
