"""sitl_mock: a PX4-like mock autopilot, the vehicle model it flies and the world it flies in.

The pure core (vehicle dynamics, world geometry, scenario format) takes values and returns values; the
MAVLink endpoint and the clock live in their own modules at the edge. Nothing here imports ``offboard``.
"""
