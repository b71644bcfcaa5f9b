"""offboard: the optical-flow landing client — control law, estimators and the MAVSDK link.

The pure core (law, setpoint conversion, estimators) takes values and returns values. ``offboard.sim`` and
``offboard.cli`` are composition roots: the only modules that may import ``sitl_mock``.
"""
