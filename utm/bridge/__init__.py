"""Bridges: real sources (ADS-B, MAVLink, ...) into the wire's ``VehicleState`` on the ``utm/v2`` key space.

:mod:`utm.bridge.publish` is the shared publisher; one module per source.
"""
