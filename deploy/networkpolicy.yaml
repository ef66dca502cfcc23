# The database answers only the coordinators (and KEDA's operator, which
# polls the queue, keda-scaledobject.yaml): workers and anything else in the
# cluster cannot reach PostgreSQL. Needs a network plugin that enforces
# NetworkPolicy (Calico, Cilium, …); without one it is accepted and ignored.
apiVersion: networking.k8s.io/v1
kind: NetworkPolicy
metadata:
  name: postgres-from-coordinators
  namespace: apex
  labels:
    app.kubernetes.io/part-of: apex
spec:
  podSelector:
    matchLabels:
      app.kubernetes.io/name: postgres
  policyTypes: ["Ingress"]
  ingress:
    - from:
        - podSelector:
            matchLabels:
              app.kubernetes.io/name: apex-coordinator
        # KEDA in its own namespace `keda` (its chart's default); drop this
        # entry without KEDA, or change it to where KEDA runs.
        - namespaceSelector:
            matchLabels:
              kubernetes.io/metadata.name: keda
          podSelector:
            matchLabels:
              app: keda-operator
      ports:
        - protocol: TCP
          port: 5432
