# The stack of compose.yaml on a secure bus: TLS, user/password authentication and the mission's access control.
#   docker/make-secrets.sh            # certificates (docker/certs) and passwords (docker/secrets), once
#   docker compose -f docker/compose.yaml -f docker/compose.secure.yaml up --build
# The router listens on tls/0.0.0.0:7447 with docker/certs/router.pem (name "router"), refuses users not in
# secrets/users.txt and lets agent i publish only agent i's state and token, the target only the target's
# (--acl-mission). Every client mounts zenoh-client-tls.json5 over zenoh-client.json5 (same commands as compose.yaml)
# and gets its CA, user and password file from the environment; passwords are compose secrets (/run/secrets/USER),
# never in a command line or an environment value. docs/deploy.md, "Secure bus".

x-secure-client: &secure-client
  volumes:
    - ./zenoh-client-tls.json5:/app/docker/zenoh-client.json5:ro
    - ./certs/ca.pem:/certs/ca.pem:ro

x-secure-env: &secure-env
  FLYCAM_ZENOH_TLS_CA: /certs/ca.pem

services:
  router:
    command: ["router", "--listen", "tls/0.0.0.0:7447", "--zenoh-tls-cert", "/certs/router.pem",
              "--zenoh-tls-key", "/run/secrets/router_key", "--users", "/run/secrets/zenoh_users",
              "--acl-mission", "mission/fc6_straight.toml"]
    volumes: ["./certs/router.pem:/certs/router.pem:ro"]
    secrets: [router_key, zenoh_users]

  target:
    <<: *secure-client
    environment: {<<: *secure-env, FLYCAM_ZENOH_USER: target, FLYCAM_ZENOH_PASSWORD_FILE: /run/secrets/target}
    secrets: [target]
  agent0:
    <<: *secure-client
    environment: {<<: *secure-env, FLYCAM_ZENOH_USER: agent0, FLYCAM_ZENOH_PASSWORD_FILE: /run/secrets/agent0}
    secrets: [agent0]
  agent1:
    <<: *secure-client
    environment: {<<: *secure-env, FLYCAM_ZENOH_USER: agent1, FLYCAM_ZENOH_PASSWORD_FILE: /run/secrets/agent1}
    secrets: [agent1]
  agent2:
    <<: *secure-client
    environment: {<<: *secure-env, FLYCAM_ZENOH_USER: agent2, FLYCAM_ZENOH_PASSWORD_FILE: /run/secrets/agent2}
    secrets: [agent2]
  agent3:
    <<: *secure-client
    environment: {<<: *secure-env, FLYCAM_ZENOH_USER: agent3, FLYCAM_ZENOH_PASSWORD_FILE: /run/secrets/agent3}
    secrets: [agent3]
  agent4:
    <<: *secure-client
    environment: {<<: *secure-env, FLYCAM_ZENOH_USER: agent4, FLYCAM_ZENOH_PASSWORD_FILE: /run/secrets/agent4}
    secrets: [agent4]
  agent5:
    <<: *secure-client
    environment: {<<: *secure-env, FLYCAM_ZENOH_USER: agent5, FLYCAM_ZENOH_PASSWORD_FILE: /run/secrets/agent5}
    secrets: [agent5]

secrets:
  router_key: {file: ./certs/router.key}
  zenoh_users: {file: ./secrets/users.txt}
  target: {file: ./secrets/target}
  agent0: {file: ./secrets/agent0}
  agent1: {file: ./secrets/agent1}
  agent2: {file: ./secrets/agent2}
  agent3: {file: ./secrets/agent3}
  agent4: {file: ./secrets/agent4}
  agent5: {file: ./secrets/agent5}
