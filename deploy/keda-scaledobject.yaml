# Scales the workers on the queue: KEDA (https://keda.sh, installed in the
# cluster separately) polls PostgreSQL with the query below and sizes
# apex-worker to (outstanding candidates / targetQueryValue), between the
# minimum and the maximum. Needs the KEDA CRDs; without KEDA leave this file
# out of kustomization.yaml (or use alternatives/hpa-queue-depth.yaml).
apiVersion: keda.sh/v1alpha1
kind: TriggerAuthentication
metadata:
  name: apex-postgres
  namespace: apex
spec:
  secretTargetRef:
    - parameter: connection
      name: apex-secrets
      key: APEX_DATABASE_URL
---
apiVersion: keda.sh/v1alpha1
kind: ScaledObject
metadata:
  name: apex-worker
  namespace: apex
spec:
  scaleTargetRef:
    name: apex-worker
  minReplicaCount: 0
  maxReplicaCount: 20
  pollingInterval: 15
  # Scale to zero only after the queue has been empty for five minutes.
  cooldownPeriod: 300
  triggers:
    - type: postgresql
      authenticationRef:
        name: apex-postgres
      metadata:
        # Candidates of running jobs still to be evaluated: waiting for a
        # worker (pending) or in a worker's hands (leased). Counting the leased
        # ones too keeps the workers that hold them from being scaled away.
        # Same tables as the coordinators' apex_queue_depth gauge (which
        # counts the pending ones only); tests/deploy_files.rs runs it on the
        # real schema.
        query: "SELECT count(*) FROM candidates c JOIN jobs j ON j.id = c.job_id WHERE j.status = 'running' AND c.status <> 'done'"
        # Candidates per worker: a worker with --threads 2 leases 4 at a time.
        targetQueryValue: "8"
        activationTargetQueryValue: "0"
