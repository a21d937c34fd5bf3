"""Free UDP ports on 127.0.0.1 for the processes of a flight (the sim, the daemon, a link emulator):
the one helper the testbed, the benches and the sim's own bench use.

The ports are chosen below the kernel's ephemeral range (``net.ipv4.ip_local_port_range``). A port
the kernel hands out for a bind to port 0 and that is then released goes back to that pool: any
socket bound to port 0 meanwhile — another flight's udpout, a router's outputs, in another test
worker — can get it before the process it was chosen for binds it ("Address already in use" at the
daemon's udpin, seen once in a loaded suite). Below the range nothing is handed out by the kernel;
each port is still checked free by binding it, all held until every port is chosen. Where the range
leaves too little room below it, the kernel's choice (port 0) is used as before."""
from __future__ import annotations

import random
import socket

# the kernel's default ephemeral range starts at 32768; the ports chosen lie in [LOW_PORT, its start)
LOW_PORT = 20000
_MIN_SPAN = 2000
_TRIES = 200


def _ephemeral_start() -> int:
    try:
        with open("/proc/sys/net/ipv4/ip_local_port_range") as f:
            return int(f.read().split()[0])
    except (OSError, ValueError, IndexError):
        return 32768


def _bind(port: int) -> socket.socket | None:
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        s.bind(("127.0.0.1", port))
    except OSError:
        s.close()
        return None
    return s


def free_udp_ports(n: int) -> list[int]:
    """``n`` distinct free UDP ports on 127.0.0.1, below the ephemeral range where it leaves room
    (all sockets held until every port is chosen)."""
    hi = _ephemeral_start()
    socks: list[socket.socket] = []
    try:
        if hi - LOW_PORT >= _MIN_SPAN:
            rng = random.SystemRandom()
            for _ in range(_TRIES):
                if len(socks) == n:
                    break
                s = _bind(rng.randrange(LOW_PORT, hi))
                if s is not None:
                    socks.append(s)
        while len(socks) < n:                   # no room below the range, or all tried were taken
            s = _bind(0)
            if s is None:
                raise OSError("no free UDP port on 127.0.0.1")
            socks.append(s)
        return [s.getsockname()[1] for s in socks]
    finally:
        for s in socks:
            s.close()


def free_udp_port() -> int:
    return free_udp_ports(1)[0]
