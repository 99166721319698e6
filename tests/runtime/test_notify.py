import os
import socket

from raptor.runtime.notify import Notifier, WatchdogPacer, socket_address


def _bind(path) -> socket.socket:
    s = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    s.bind(str(path))
    s.settimeout(1.0)
    return s


def test_messages_arrive_as_datagrams(tmp_path):
    sock = _bind(tmp_path / "notify")
    n = Notifier({"NOTIFY_SOCKET": str(tmp_path / "notify")})
    assert n.ready("row 0")
    assert n.status("paused: operator")
    assert n.watchdog()
    assert n.stopping()
    got = [sock.recv(4096) for _ in range(4)]
    assert got == [b"READY=1\nSTATUS=row 0", b"STATUS=paused: operator", b"WATCHDOG=1",
                   b"STOPPING=1\nSTATUS=stopping"]
    assert n.sent == 4 and n.errors == 0


def test_abstract_socket_names(tmp_path):
    assert socket_address("@raptor/notify") == b"\0raptor/notify"
    name = f"raptor-test-{os.getpid()}"
    sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    sock.bind(b"\0" + name.encode())
    sock.settimeout(1.0)
    assert Notifier({"NOTIFY_SOCKET": "@" + name}).watchdog()
    assert sock.recv(100) == b"WATCHDOG=1"


def test_without_notify_socket_it_is_a_no_op():
    n = Notifier({})
    assert not n.enabled and not n.ready("x") and n.sent == 0 and n.watchdog_s is None


def test_a_vanished_socket_is_counted_not_raised(tmp_path):
    n = Notifier({"NOTIFY_SOCKET": str(tmp_path / "gone")})
    assert not n.watchdog()
    assert n.errors == 1 and n.last_error


def test_watchdog_usec_and_pid():
    assert Notifier({"NOTIFY_SOCKET": "/x", "WATCHDOG_USEC": "4000000"}).watchdog_s == 4.0
    other = Notifier({"WATCHDOG_USEC": "4000000", "WATCHDOG_PID": str(os.getpid() + 1)})
    assert other.watchdog_s is None
    assert Notifier({"WATCHDOG_USEC": "4000000", "WATCHDOG_PID": str(os.getpid())}) \
        .watchdog_s == 4.0


def test_pacer_pings_every_half_timeout():
    p = WatchdogPacer(2.0)
    assert p.due(0.0)
    p.pinged(0.0)
    assert not p.due(0.9)
    assert p.due(1.0)
    assert not WatchdogPacer(None).due(100.0)
