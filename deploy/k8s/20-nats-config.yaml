# deploy/nats/nats-server.conf, indented (tests/tests/deploy.rs checks that the two agree).
apiVersion: v1
kind: ConfigMap
metadata:
  name: nats-config
  namespace: hmas
data:
  nats-server.conf: |
    # NATS server for hmas remote workers: authentication required, least privilege per role.
    #
    # Passwords are not in this file: nats-server reads $HMAS_COORDINATOR_PASSWORD and
    # $HMAS_WORKER_PASSWORD from its environment (systemd EnvironmentFile, Kubernetes Secret).
    # The subjects assume the default prefix `hmas` (`hmas run --nats-subject`, `hmas worker
    # --subject`); adapt them if a run uses another prefix.
    #
    # Start: HMAS_COORDINATOR_PASSWORD=... HMAS_WORKER_PASSWORD=... nats-server -c nats-server.conf
    
    port: 4222
    # Bounded so that a misbehaving client cannot flood the server; an hmas message is < 1 KiB,
    # a registration reply carries the config (~10 KiB).
    max_payload: 1MB
    
    # For TLS between hosts (recommended off a private network), uncomment and point to your files;
    # clients then add --nats-tls-ca FILE (and --nats-tls-cert/--nats-tls-key for mutual TLS).
    # tls {
    #   cert_file: "/etc/nats/tls/server.pem"
    #   key_file:  "/etc/nats/tls/server-key.pem"
    #   ca_file:   "/etc/nats/tls/ca.pem"
    #   verify:    false
    # }
    
    authorization {
      # The coordinator answers registrations and heartbeats (replies go to the workers' inboxes),
      # sends candidates to each worker's own subject and collects results.
      COORDINATOR = {
        publish:   ["hmas.work.>", "hmas.stop", "_INBOX.>"]
        subscribe: ["hmas.register", "hmas.heartbeat", "hmas.result.>"]
      }
      # A worker registers, heartbeats and answers candidates; it listens on its own work subject,
      # the stop subject and its request inbox.
      WORKER = {
        publish:   ["hmas.register", "hmas.heartbeat", "hmas.result.>"]
        subscribe: ["hmas.work.>", "hmas.stop", "_INBOX.>"]
      }
      users = [
        { user: coordinator, password: $HMAS_COORDINATOR_PASSWORD, permissions: $COORDINATOR }
        { user: worker,      password: $HMAS_WORKER_PASSWORD,      permissions: $WORKER }
      ]
    }
