"""Zenoh's own security, configured by utm: a deployment CA, credentials, and the router's access control.

- :mod:`utm.bus.ca`: X.509 (``cryptography``): the CA and the certificates it issues.
- :mod:`utm.bus.deployment`: the bus directory (``utm bus init``), issuing credentials into the registry.
- :mod:`utm.bus.acl`: the router's ``access_control``, deny by default, per-operator rules from the registry.
- :mod:`utm.bus.router`: a router that reloads when the registry's credentials in force change.

See ``docs/bus.md``.
"""
