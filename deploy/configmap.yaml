# Settings that are not secret. The workers read APEX_URL (the coordinators'
# Service); the coordinators' own flags are in coordinator.yaml.
apiVersion: v1
kind: ConfigMap
metadata:
  name: apex-config
  namespace: apex
  labels:
    app.kubernetes.io/part-of: apex
data:
  APEX_URL: http://apex-coordinator.apex.svc.cluster.local:8080
  RUST_LOG: info
