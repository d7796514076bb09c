# One GA run as a Job: remote workers only (--workers 0), results on a volume. The Job's pod
# restarts resume the run from its checkpoint. Read the results with
#   kubectl -n hmas cp <pod>:/var/lib/hmas/study1 ./study1   (while the pod exists)
# or mount the claim elsewhere.
apiVersion: v1
kind: PersistentVolumeClaim
metadata:
  name: hmas-runs
  namespace: hmas
spec:
  accessModes: [ReadWriteOnce]
  resources:
    requests: {storage: 1Gi}
---
apiVersion: batch/v1
kind: Job
metadata:
  name: hmas-study1
  namespace: hmas
spec:
  backoffLimit: 4
  template:
    spec:
      restartPolicy: OnFailure
      securityContext:
        runAsUser: 10001
        fsGroup: 10001
      containers:
        - name: coordinator
          image: hmas:0.1.0
          command: ["/bin/sh", "-c"]
          args:
            - |
              if [ -f /var/lib/hmas/study1/checkpoint.bin ]; then
                exec hmas resume /var/lib/hmas/study1 --workers 0 --nats nats://nats:4222
              else
                exec hmas run --out /var/lib/hmas/study1 --workers 0 --nats nats://nats:4222
              fi
          env:
            - {name: HMAS_NATS_USER, value: coordinator}
            - name: HMAS_NATS_PASSWORD
              valueFrom: {secretKeyRef: {name: hmas-nats, key: coordinator-password}}
          resources:
            requests: {cpu: 500m, memory: 256Mi}
          volumeMounts:
            - {name: runs, mountPath: /var/lib/hmas}
      volumes:
        - name: runs
          persistentVolumeClaim: {claimName: hmas-runs}
