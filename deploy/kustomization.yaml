# kubectl apply -k deploy/
apiVersion: kustomize.config.k8s.io/v1beta1
kind: Kustomization
namespace: apex
resources:
  - namespace.yaml
  - configmap.yaml
  - secret.yaml
  - postgres.yaml
  - networkpolicy.yaml
  - coordinator.yaml
  - worker.yaml
  - keda-scaledobject.yaml
# Point the manifests at the image you pushed, e.g.:
# images:
#   - name: apex
#     newName: registry.example.com/team/apex
#     newTag: 0.1.0
