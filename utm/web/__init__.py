"""The live airspace page, served by the service itself (same origin as the API, nothing external).

- :mod:`~utm.web.routes`: the static page (``/``, ``/ui/...``), the live and replay WebSockets,
  ``GET /v1/recordings``;
- :mod:`~utm.web.session`, :mod:`~utm.web.protocol`: the stream (binary track frames, JSON status and alerts);
- :mod:`~utm.web.sources`, :mod:`~utm.web.replay`: the running monitor, or a recording;
- :mod:`~utm.web.access`: the API key behind a WebSocket and what its role may see.

The traffic picture comes from the monitor's read-only :class:`utm.monitor.picture.PictureTap`.
"""

from utm.web.component import web_component

__all__ = ["web_component"]
