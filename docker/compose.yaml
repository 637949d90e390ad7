# The full stack of `flycam-sitl fly mission/fc6_straight.toml` as services on one compose network:
#   docker compose -f docker/compose.yaml up --build
# router: zenoh router (the agents' bus); sitl: the 6 simulated PX4-like vehicles; target: the moving target;
# agent0..agent5: one formation agent per drone. Agents talk first to their vehicle's API link (udpout to
# sitl:14580+i), and the vehicle answers the address it hears from; the target follows vehicle 1's clock through
# its GCS link (sitl:18570). Add agents by copying a block and bumping --id and the port.
# docs/deploy.md explains spreading agents over several hosts; compose.secure.yaml is the TLS + users + ACL overlay.

x-flycam: &flycam
  image: flycam-sitl:latest
  build:
    context: ..
    dockerfile: docker/Dockerfile
  restart: "no"
  init: true

x-agent: &agent
  <<: *flycam
  depends_on: [router, sitl]

services:
  router:
    <<: *flycam
    command: ["router", "--listen", "tcp/0.0.0.0:7447"]
    ports: ["7447:7447"]

  sitl:
    <<: *flycam
    command: ["sitl", "--vehicles", "6", "--bind", "0.0.0.0", "--airframe", "vehicles/lee2010.toml",
              "--base-port", "14540", "--gcs-port", "14550", "--tlog", "/out/tlogs"]
    volumes: ["./out:/out"]

  target:
    <<: *flycam
    depends_on: [router, sitl]
    command: ["target", "--mission", "mission/fc6_straight.toml", "--zenoh", "docker/zenoh-client.json5",
              "--clock", "mavlink:udpout:sitl:18570"]

  agent0:
    <<: *agent
    command: ["agent", "--id", "0", "--mavlink", "udpout:sitl:14580", "--mission", "mission/fc6_straight.toml",
              "--zenoh", "docker/zenoh-client.json5"]
  agent1:
    <<: *agent
    command: ["agent", "--id", "1", "--mavlink", "udpout:sitl:14581", "--mission", "mission/fc6_straight.toml",
              "--zenoh", "docker/zenoh-client.json5"]
  agent2:
    <<: *agent
    command: ["agent", "--id", "2", "--mavlink", "udpout:sitl:14582", "--mission", "mission/fc6_straight.toml",
              "--zenoh", "docker/zenoh-client.json5"]
  agent3:
    <<: *agent
    command: ["agent", "--id", "3", "--mavlink", "udpout:sitl:14583", "--mission", "mission/fc6_straight.toml",
              "--zenoh", "docker/zenoh-client.json5"]
  agent4:
    <<: *agent
    command: ["agent", "--id", "4", "--mavlink", "udpout:sitl:14584", "--mission", "mission/fc6_straight.toml",
              "--zenoh", "docker/zenoh-client.json5"]
  agent5:
    <<: *agent
    command: ["agent", "--id", "5", "--mavlink", "udpout:sitl:14585", "--mission", "mission/fc6_straight.toml",
              "--zenoh", "docker/zenoh-client.json5"]
