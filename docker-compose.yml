# shoal as separate processes joined by one Zenoh router.
#
#   docker-compose --profile radio up # router, bridge on a real radio, twin, missions, gateway, recorder
#   docker-compose --profile sim up   # the same with three simulated fish instead of a radio
#
# Keys and tokens: put the fleet file (mode 0600, owned by uid 10001) in
# ./deploy/fleet.toml and the operator token in the environment
# (SHOAL_OPERATOR_TOKEN) or an .env file beside this one. See README, "Deployment".
# Kept to the compose keys docker-compose 1.29 understands (validated offline in CI).
version: "3.8"

x-shoal: &shoal
  image: shoal:latest
  build: .
  restart: unless-stopped
  environment:
    RUST_LOG: "info,zenoh=warn"

services:
  router:
    <<: *shoal
    command: ["router", "--listen", "tcp/0.0.0.0:7447", "--no-multicast-scouting"]
    ports:
      - "7447:7447"

  # Between machines: the router with mutual TLS and access control
  # (deploy/zenoh-router.json5; put ca.pem, router.pem, router.key in deploy/tls/).
  # Services on other hosts then connect with deploy/zenoh-client.json5 and their
  # own certificate (CN = their role). `docker-compose --profile tls up router-tls`.
  router-tls:
    <<: *shoal
    volumes:
      - "./deploy/zenoh-router.json5:/etc/shoal/zenoh-router.json5:ro"
      - "./deploy/tls:/etc/shoal/tls:ro"
    command: ["router", "--listen", "tls/0.0.0.0:7447", "--zenoh-config", "/etc/shoal/zenoh-router.json5"]
    ports:
      - "7447:7447"
    profiles: ["tls"]

  bridge:
    <<: *shoal
    # The radio: the APC220's USB adapter. A stable path from udev
    # (/dev/serial/by-id/...) survives replugging; map it to the same path inside.
    devices:
      - "/dev/ttyUSB0:/dev/ttyUSB0"
    group_add:
      - dialout
    volumes:
      - "./deploy/fleet.toml:/etc/shoal/fleet.toml:ro"
    command: ["bridge", "--fleet-file", "/etc/shoal/fleet.toml",
              "--mode", "client", "--connect", "tcp/router:7447", "--no-multicast-scouting"]
    depends_on: [router]
    profiles: ["radio"]

  twin:
    <<: *shoal
    volumes:
      - "twin-state:/var/lib/shoal/twin"
    command: ["twin", "--state-dir", "/var/lib/shoal/twin",
              "--mode", "client", "--connect", "tcp/router:7447", "--no-multicast-scouting"]
    depends_on: [router]

  missions:
    <<: *shoal
    volumes:
      - "missions-state:/var/lib/shoal/missions"
    command: ["missions", "--state-dir", "/var/lib/shoal/missions",
              "--mode", "client", "--connect", "tcp/router:7447", "--no-multicast-scouting"]
    depends_on: [router]

  gateway:
    <<: *shoal
    environment:
      RUST_LOG: "info,zenoh=warn"
      SHOAL_OPERATOR_TOKEN: "${SHOAL_OPERATOR_TOKEN:?set SHOAL_OPERATOR_TOKEN}"
    command: ["gateway", "--http", "0.0.0.0:8080",
              "--mode", "client", "--connect", "tcp/router:7447", "--no-multicast-scouting"]
    ports:
      - "8080:8080"
    depends_on: [router]

  recorder:
    <<: *shoal
    volumes:
      - "logs:/var/lib/shoal/logs"
    command: ["record", "--dir", "/var/lib/shoal/logs",
              "--mode", "client", "--connect", "tcp/router:7447", "--no-multicast-scouting"]
    depends_on: [router]

  # Simulated fish and their bridge in one container: the bridge opens the fish's
  # pseudo-terminals, which live in this container's /dev/pts.
  sim:
    <<: *shoal
    entrypoint: ["/bin/sh", "-c"]
    command:
      - >-
        shoal sim --fish 3 --fleet-file /tmp/fleet.toml --port-dir /tmp/ports
        --mode client --connect tcp/router:7447 --no-multicast-scouting &
        sleep 1 &&
        exec shoal bridge --fleet-file /tmp/fleet.toml
        --mode client --connect tcp/router:7447 --no-multicast-scouting
    depends_on: [router]
    profiles: ["sim"]

volumes:
  logs: {}
  twin-state: {}
  missions-state: {}
