"""Composition root for simulation: wires the client's law and estimators to sitl_mock's vehicle and world.

The only place, with offboard.cli, where ``offboard`` code imports ``sitl_mock``.
"""
