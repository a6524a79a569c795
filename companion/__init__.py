"""Detect-and-avoid companion service for drones: MAVLink in, avoidance missions out."""

__version__ = "0.1.0"
