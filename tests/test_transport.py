"""The port checks of fleet/net/transport.py, with plain sockets on loopback."""

from __future__ import annotations

import socket

from fleet.net.transport import port_is_free


def test_a_port_whose_last_connection_waits_in_time_wait_is_free_and_a_listened_one_is_not():
    """`--port P` and `--view-port P` right after a run on P: its closed connections linger in
    TIME_WAIT for a minute, and a listener (which sets SO_REUSEADDR, as Zenoh's and the view's do)
    may bind P again; only a process listening on P holds it."""
    with socket.socket() as listener:
        listener.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        listener.bind(("127.0.0.1", 0))
        listener.listen()
        port = listener.getsockname()[1]
        assert not port_is_free(port)
        with socket.create_connection(("127.0.0.1", port)) as client:
            served, _ = listener.accept()
            served.close()  # the listening side closes first: its end of the connection waits in TIME_WAIT
            assert client.recv(1) == b""
    assert port_is_free(port)
