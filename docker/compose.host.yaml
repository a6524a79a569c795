# The companion alone, for an autopilot outside Docker (ArduPilot/PX4 SITL on this host, or a
# flight controller whose telemetry is bridged to UDP by mavlink-router or MAVProxy). The
# companion listens on UDP 14550 of the host; point the autopilot (or the router) at it:
#   ArduPilot SITL:  sim_vehicle.py -v ArduCopter --out=udp:127.0.0.1:14550
#   MAVProxy:        --out=udp:127.0.0.1:14550        mavlink-router: a UdpEndpoint to 14550
# Run from the repository root:
#   docker compose -f docker/compose.host.yaml up --build
# Choose the preset for your autopilot in the config volume below (arducopter, arduplane, px4).

name: daa-companion-host

services:
  companion:
    build:
      context: ..
      dockerfile: docker/Dockerfile
    image: daa-companion:latest
    network_mode: host        # the autopilot's UDP stream arrives on the host's interfaces
    command:
      - companion
      - --config
      - /etc/companion/companion.yaml
      - --connect
      - udpin:0.0.0.0:14550
      - --events
      - /var/lib/companion/events.jsonl
    volumes:
      - ../config/arducopter.yaml:/etc/companion/companion.yaml:ro
      - companion-state:/var/lib/companion
    # For a serial link instead: --connect /dev/ttyACM0,115200 in the command above, and
    # devices: ["/dev/ttyACM0:/dev/ttyACM0"] (the image's user is in the dialout group).
    stop_signal: SIGINT
    stop_grace_period: 30s
    restart: unless-stopped

volumes:
  companion-state:
