"""utm.loopback: the port it names is free on 127.0.0.1 for the socket kind asked."""

from __future__ import annotations

import socket

import pytest

from utm.loopback import free_port


@pytest.mark.parametrize("kind", [socket.SOCK_STREAM, socket.SOCK_DGRAM])
def test_the_port_can_be_bound_on_loopback_with_the_kind_asked(kind: socket.SocketKind) -> None:
    port = free_port(kind)
    assert 0 < port < 65536
    with socket.socket(socket.AF_INET, kind) as s:
        s.bind(("127.0.0.1", port))
        assert s.getsockname()[1] == port


def test_tcp_is_the_default() -> None:
    port = free_port()
    with socket.create_server(("127.0.0.1", port)) as s:
        assert s.getsockname()[1] == port
