"""Free TCP ports for the Python tests and benchmarks."""

import socket

_GIVEN_PORTS = set()


def free_port():
    """A port nothing listens on now and not given before in this process
    (the kernel can hand a just-closed port out again)."""
    for _ in range(100):
        with socket.socket() as s:
            s.bind(("127.0.0.1", 0))
            port = s.getsockname()[1]
        if port not in _GIVEN_PORTS:
            break
    _GIVEN_PORTS.add(port)
    return port
