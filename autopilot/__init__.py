"""A quadcopter autopilot in Python: Madgwick filter, PID cascade, flight modes, MAVLink."""

__version__ = "0.1.0"
