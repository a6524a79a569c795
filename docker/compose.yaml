# The bundled SITL vehicle and the companion on a private network, flying the demo scenario in
# real time. From the repository root:
#   docker compose -f docker/compose.yaml up --build
#   podman-compose -f docker/compose.yaml up --build          (or podman with the docker CLI)
# A ground station on the host: udpout:127.0.0.1:14555 (MAVProxy --master=udpout:127.0.0.1:14555,
# QGC "UDP" link to 127.0.0.1:14555); it sees the companion's COLLISION/STATUSTEXT because the
# sim routes between its peers like ArduPilot. The live table: docker compose -f
# docker/compose.yaml exec companion companion status --connect udpout:sim-vehicle:14555
# A test (tests/deploy/test_deploy_docker_files.py) checks every command, flag and path here against
# the real CLI and the files in config/.

name: daa-companion

x-image: &image
  build:
    context: ..
    dockerfile: docker/Dockerfile
  image: daa-companion:latest

services:
  sim-vehicle:
    <<: *image
    command:
      - sim-vehicle
      - --scenario
      - /usr/share/companion/config/scenarios/demo.yaml
      - --mavlink
      - udpin:0.0.0.0:14555
      - --speedup
      - "1"
      - --summary
      - /var/lib/companion/summary.json
      - --truth
      - /var/lib/companion/truth.jsonl
    healthcheck:
      disable: true           # the image's check is about the companion
    networks: [daa]
    ports:
      - "127.0.0.1:14555:14555/udp"   # host loopback only: for a ground station on this machine
    volumes:
      - sim-out:/var/lib/companion
    restart: "no"             # the sim ends with its scenario and writes the summary

  companion:
    <<: *image
    command:
      - companion
      - --config
      - /etc/companion/companion.yaml
      - --connect
      - udpout:sim-vehicle:14555
      - --events
      - /var/lib/companion/events.jsonl
    environment:
      # Health probe over a second link to the sim's shared port (see the Dockerfile).
      COMPANION_HEALTH_URL: udpout:sim-vehicle:14555
    depends_on:
      - sim-vehicle
    networks: [daa]
    volumes:
      - ../config/companion.yaml:/etc/companion/companion.yaml:ro
      - companion-state:/var/lib/companion
    stop_signal: SIGINT       # clean shutdown: restores the operator's mission if an avoidance is on
    stop_grace_period: 30s    # the restore may take a few mission transfers
    restart: unless-stopped

networks:
  daa: {}                     # a private bridge network: the services reach each other by name

volumes:
  sim-out:
  companion-state:
