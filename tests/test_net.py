"""Free UDP ports for a flight's processes: distinct, bindable, below the kernel's ephemeral range
(a released ephemeral port can be handed to any socket bound to port 0 before its user binds it)."""
from __future__ import annotations

import socket

from fc_common import net


def test_ports_are_distinct_free_and_below_the_ephemeral_range():
    hi = net._ephemeral_start()
    ports = net.free_udp_ports(8)
    assert len(set(ports)) == 8
    if hi - net.LOW_PORT >= net._MIN_SPAN:
        assert all(net.LOW_PORT <= p < hi for p in ports), (ports, hi)
    for p in ports:
        s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        s.bind(("127.0.0.1", p))               # released: its user can bind it
        s.close()


def test_a_taken_port_is_not_chosen_and_no_room_falls_back_to_the_kernel(monkeypatch):
    held = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    held.bind(("127.0.0.1", 0))
    taken = held.getsockname()[1]
    try:
        # every candidate the taken one: none is free below the range, the kernel's choice is used
        monkeypatch.setattr(net.random.SystemRandom, "randrange", lambda self, a, b: taken)
        monkeypatch.setattr(net, "_ephemeral_start", lambda: net.LOW_PORT + net._MIN_SPAN)
        (p,) = net.free_udp_ports(1)
        assert p != taken
        monkeypatch.setattr(net, "_ephemeral_start", lambda: net.LOW_PORT + 10)
        assert net.free_udp_port() != taken
    finally:
        held.close()
