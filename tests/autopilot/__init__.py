"""The real-autopilot lane: ArduPilot and PX4 SITL, a pymavlink ground station, the real
``companion`` process, and ADS-B intruders on collision courses (see docs/deployment.md)."""
