"""Bundled point-mass SITL vehicle: an autopilot-like MAVLink peer that simulates traffic."""
