# Remote workers: scale with `kubectl -n hmas scale deployment/hmas-worker --replicas=N`.
# Each pod joins every run announced on NATS (subject prefix `hmas`) and takes the run's config
# from the coordinator. One evaluation thread per requested CPU.
apiVersion: apps/v1
kind: Deployment
metadata:
  name: hmas-worker
  namespace: hmas
spec:
  replicas: 4
  selector:
    matchLabels: {app: hmas-worker}
  template:
    metadata:
      labels: {app: hmas-worker}
    spec:
      terminationGracePeriodSeconds: 5
      securityContext:
        runAsNonRoot: true
        runAsUser: 10001
      containers:
        - name: worker
          image: hmas:0.1.0
          args: ["worker", "--nats", "nats://nats:4222", "--threads", "1"]
          env:
            # The replicas of this Deployment share the NATS user worker1 (they trust each
            # other); a second Deployment with worker2 is kept apart from this one.
            - {name: HMAS_NATS_USER, value: worker1}
            - name: HMAS_NATS_PASSWORD
              valueFrom: {secretKeyRef: {name: hmas-nats, key: worker1-password}}
          resources:
            requests: {cpu: "1", memory: 64Mi}
            limits: {cpu: "1", memory: 256Mi}
          securityContext:
            allowPrivilegeEscalation: false
            readOnlyRootFilesystem: true
            capabilities: {drop: [ALL]}
