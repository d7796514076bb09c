apiVersion: apps/v1
kind: Deployment
metadata:
  name: nats
  namespace: hmas
spec:
  replicas: 1
  selector:
    matchLabels: {app: nats}
  template:
    metadata:
      labels: {app: nats}
    spec:
      containers:
        - name: nats
          image: nats:2.10-alpine
          args: ["-c", "/etc/nats/nats-server.conf", "-m", "8222"]
          env:
            - name: HMAS_COORDINATOR_PASSWORD
              valueFrom: {secretKeyRef: {name: hmas-nats, key: coordinator-password}}
            - name: HMAS_WORKER1_PASSWORD
              valueFrom: {secretKeyRef: {name: hmas-nats, key: worker1-password}}
            - name: HMAS_WORKER2_PASSWORD
              valueFrom: {secretKeyRef: {name: hmas-nats, key: worker2-password}}
          ports:
            - {name: client, containerPort: 4222}
            - {name: monitor, containerPort: 8222}
          readinessProbe:
            httpGet: {path: /healthz, port: 8222}
          resources:
            requests: {cpu: 100m, memory: 64Mi}
            limits: {memory: 256Mi}
          volumeMounts:
            - {name: config, mountPath: /etc/nats}
      volumes:
        - name: config
          configMap: {name: nats-config}
---
apiVersion: v1
kind: Service
metadata:
  name: nats
  namespace: hmas
spec:
  selector: {app: nats}
  ports:
    - {name: client, port: 4222, targetPort: client}
