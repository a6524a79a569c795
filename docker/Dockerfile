# Companion (and the bundled sim-vehicle) image. Build from the repository root:
#   docker build -f docker/Dockerfile -t daa-companion .
# Config: mount yours at /etc/companion/companion.yaml (the image carries config/companion.yaml
# there, i.e. the defaults). Presets and scenarios: /usr/share/companion/config/.
# State (companion-state.json, events): /var/lib/companion, the working directory; make it a volume.
# See docs/deployment.md.

ARG PYTHON_IMAGE=python:3.11-slim-bookworm

# ---- build: a wheel of the project and its runtime dependencies, nothing else
FROM ${PYTHON_IMAGE} AS build
WORKDIR /src
COPY pyproject.toml README.md ./
COPY companion ./companion
COPY sim_vehicle ./sim_vehicle
# The project itself, not a registry package: its dependencies are bounded in pyproject.toml.
# hadolint ignore=DL3013
RUN pip install --no-cache-dir --disable-pip-version-check --prefix=/install ".[serial]"

# ---- runtime
FROM ${PYTHON_IMAGE}
LABEL org.opencontainers.image.title="daa-companion" \
      org.opencontainers.image.description="Detect-and-avoid companion service for MAVLink drones"
ENV PYTHONDONTWRITEBYTECODE=1 \
    PYTHONUNBUFFERED=1 \
    COMPANION_HEALTH_URL=""
COPY --from=build /install /usr/local
COPY config /usr/share/companion/config
COPY config/companion.yaml /etc/companion/companion.yaml
# A fixed uid so that a host directory mounted at /var/lib/companion can be chowned to it.
# dialout: serial links (/dev/ttyACM0, /dev/serial0) passed in with --device.
RUN useradd --system --uid 10001 --user-group --groups dialout --home-dir /var/lib/companion --create-home \
        --shell /usr/sbin/nologin companion
WORKDIR /var/lib/companion
VOLUME ["/var/lib/companion"]
USER 10001:10001
# MAVLink: the companion as udpin (host autopilot sends here), the sim's default port.
EXPOSE 14550/udp 14555/udp
# With COMPANION_HEALTH_URL set (a second link to the same vehicle, e.g. the sim's shared port),
# healthy = the vehicle's heartbeat is live there and the companion's own heartbeat is routed to
# it. Without it, only that the service process is up.
HEALTHCHECK --interval=30s --timeout=15s --start-period=20s --retries=3 \
    CMD ["/bin/sh", "-c", "if [ -n \"$COMPANION_HEALTH_URL\" ]; then companion status --check --connect \"$COMPANION_HEALTH_URL\" --interval 1 --count 5; else kill -0 1; fi"]
CMD ["companion", "--config", "/etc/companion/companion.yaml", "--events", "/var/lib/companion/events.jsonl"]
