"""A small utm cluster on this machine, each part its own process (``utm cluster up``, tests, benchmarks).

- :mod:`utm.cluster.cluster`: :class:`Cluster` and :class:`ClusterSpec`: the registry, the secured bus, a mesh
  of routers, monitor workers, the API and a recorder, started in order, checked ready, stopped in reverse.
- :mod:`utm.cluster.postgres`: a throw-away PostgreSQL server (``initdb``, ``postgres`` on a free port).
- :mod:`utm.cluster.processes`: a child process with its log, its readiness wait and its stop by pid.

See ``docs/deployment.md`` ("A cluster on one machine").
"""

from utm.cluster.cluster import Cluster, ClusterSpec, RouterNode
from utm.cluster.processes import Child, NotReadyError

__all__ = ["Child", "Cluster", "ClusterSpec", "NotReadyError", "RouterNode"]
