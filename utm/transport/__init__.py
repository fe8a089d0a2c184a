"""Transport: Zenoh session configuration and publish/subscribe of wire payloads.

::

    from utm.transport import open_session, ZenohBus, Delivery
    with open_session(settings) as session:
        bus = ZenohBus(session)
        pub = bus.publisher(keys.state_key(airspace, "my-operator", "uav-1"), Delivery.MONITORED)
        pub.put(encode(state))
"""

from __future__ import annotations

from utm.transport.bus import (
    DEFAULT_CAPACITY,
    Bus,
    Delivery,
    InMemoryBus,
    PayloadPublisher,
    Received,
    SampleQueue,
    Subscription,
    ZenohBus,
    ZenohPublisher,
    delivery_for_kind,
    wait_for_subscribers,
)
from utm.transport.zenoh_session import (
    TlsFiles,
    ZenohMode,
    build_config,
    config_from_settings,
    load_config_file,
    open_session,
    require_secure_bus,
    tls_from_settings,
)

__all__ = [
    "DEFAULT_CAPACITY",
    "Bus",
    "Delivery",
    "InMemoryBus",
    "PayloadPublisher",
    "Received",
    "SampleQueue",
    "Subscription",
    "TlsFiles",
    "ZenohBus",
    "ZenohMode",
    "ZenohPublisher",
    "build_config",
    "config_from_settings",
    "delivery_for_kind",
    "load_config_file",
    "open_session",
    "require_secure_bus",
    "tls_from_settings",
    "wait_for_subscribers",
]
