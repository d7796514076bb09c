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
    # Passwords are not in this file: nats-server reads $HMAS_COORDINATOR_PASSWORD,
    # $HMAS_WORKER1_PASSWORD and $HMAS_WORKER2_PASSWORD from its environment (systemd
    # EnvironmentFile, Kubernetes Secret); every variable must be set.
    # The subjects assume the default prefix `hmas` (`hmas run --nats-subject`, `hmas worker
    # --subject`); adapt them if a run uses another prefix.
    #
    # Start: HMAS_COORDINATOR_PASSWORD=... HMAS_WORKER1_PASSWORD=... HMAS_WORKER2_PASSWORD=... \
    #          nats-server -c nats-server.conf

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
      # The coordinator answers registrations and heartbeats (allow_responses: only to the reply
      # subject of a request it received), sends candidates to each worker's own subject and
      # collects results.
      COORDINATOR = {
        publish:   ["hmas.work.>", "hmas.stop"]
        subscribe: ["hmas.register", "hmas.heartbeat", "hmas.result.>"]
        allow_responses: true
      }
      # One user per worker host (or per Kubernetes worker Deployment). A worker registers,
      # heartbeats and answers; it can read only its own branch of the work subjects
      # (hmas.work.<user>.>) and its own inbox (hmas uses the prefix _INBOX_<user>), so no worker can
      # read another's candidates, registration secret or replies, nor answer in its name.
      # To add a host: copy a worker line, change the user name in all three places and give the
      # server its password variable.
      users = [
        { user: coordinator, password: $HMAS_COORDINATOR_PASSWORD, permissions: $COORDINATOR }
        { user: worker1, password: $HMAS_WORKER1_PASSWORD, permissions: {
            publish:   ["hmas.register", "hmas.heartbeat", "hmas.result.>"]
            subscribe: ["hmas.work.worker1.>", "hmas.stop", "_INBOX_worker1.>"] } }
        { user: worker2, password: $HMAS_WORKER2_PASSWORD, permissions: {
            publish:   ["hmas.register", "hmas.heartbeat", "hmas.result.>"]
            subscribe: ["hmas.work.worker2.>", "hmas.stop", "_INBOX_worker2.>"] } }
      ]
    }
