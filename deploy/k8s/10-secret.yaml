# Replace the passwords before applying (or create the Secret with
#   kubectl -n hmas create secret generic hmas-nats \
#     --from-literal=coordinator-password="$(openssl rand -hex 24)" \
#     --from-literal=worker1-password="$(openssl rand -hex 24)" \
#     --from-literal=worker2-password="$(openssl rand -hex 24)"
# and skip this file).
apiVersion: v1
kind: Secret
metadata:
  name: hmas-nats
  namespace: hmas
type: Opaque
stringData:
  coordinator-password: CHANGE-ME-coordinator
  worker1-password: CHANGE-ME-worker1
  worker2-password: CHANGE-ME-worker2
