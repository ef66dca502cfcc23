apiVersion: v1
kind: Namespace
metadata:
  name: apex
  labels:
    app.kubernetes.io/part-of: apex
