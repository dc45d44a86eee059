"""The live view's bounds: a client cap, a handshake deadline, a per-client backlog that keeps
slow clients' memory small, a listener that survives running out of file descriptors, and a
warning when it listens beyond loopback. Real WebSocket clients and raw sockets on loopback.
"""

import json
import socket
import subprocess
import sys
import textwrap
import time

import pytest

pytestmark = pytest.mark.dds

SUBPROTOCOL = "foxglove.sdk.v1"


def subscribe_all(url: str):
    """A WebSocket client subscribed to every channel the view advertises (sync client)."""
    from websockets.sync.client import connect

    client = connect(url, subprotocols=[SUBPROTOCOL], open_timeout=10)
    channels = []
    deadline = time.monotonic() + 10
    while len(channels) < 3 and time.monotonic() < deadline:
        message = client.recv(timeout=10)
        if isinstance(message, str) and json.loads(message)["op"] == "advertise":
            channels += [c["id"] for c in json.loads(message)["channels"]]
    client.send(
        json.dumps(
            {
                "op": "subscribe",
                "subscriptions": [{"id": k, "channelId": c} for k, c in enumerate(channels)],
            }
        )
    )
    return client


def wait_for(predicate, timeout: float = 10.0) -> bool:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if predicate():
            return True
        time.sleep(0.02)
    return predicate()


@pytest.fixture
def view():
    from dac_ros.live_view import LiveView

    live = LiveView("/cam/image", "/dac_node", port=0, max_clients=2)
    yield live
    live.close()


def test_clients_over_the_cap_are_refused_and_counted(view):
    from websockets.exceptions import InvalidStatus

    first, second = subscribe_all(view.url), subscribe_all(view.url)
    try:
        with pytest.raises(InvalidStatus, match="503"):
            subscribe_all(view.url)
        assert view.gate.refused["over the client cap"] == 1 and view.gate.clients == 2
    finally:
        first.close()
    assert wait_for(lambda: view.gate.clients == 1)
    subscribe_all(view.url).close()  # room again
    second.close()
    values = view.gate.diagnostic_values()
    assert values["live view refused, over the client cap (since start)"] == "1"


def test_connections_without_a_handshake_are_closed_and_counted(view, monkeypatch):
    from dac_ros import live_view

    monkeypatch.setattr(live_view, "HANDSHAKE_TIMEOUT", 0.3)
    silent = [socket.create_connection(("127.0.0.1", view.port)) for _ in range(3)]
    try:
        for sock in silent:
            sock.settimeout(10)
            assert sock.recv(1) == b""  # closed by the gate
        assert view.gate.refused["no handshake in time"] == 3
        flood = [
            socket.create_connection(("127.0.0.1", view.port))
            for _ in range(live_view.PENDING_HANDSHAKES + 5)
        ]
        assert wait_for(lambda: view.gate.refused["too many pending handshakes"] == 5)
        for sock in flood:
            sock.close()
        subscribe_all(view.url).close()
    finally:
        for sock in silent:
            sock.close()


SERVING_CHILD = textwrap.dedent("""
    import os, resource, sys, time
    import numpy as np
    from dac_ros.live_view import LiveView

    max_clients, fd_limit = int(sys.argv[1]), int(sys.argv[2])
    view = LiveView("/cam/image", "/dac_node", port=0, max_clients=max_clients)
    messages = view._messages
    frame = np.random.default_rng(1).integers(0, 256, 120_000, dtype=np.uint8).tobytes()
    if fd_limit:
        resource.setrlimit(resource.RLIMIT_NOFILE, (fd_limit, resource.getrlimit(
            resource.RLIMIT_NOFILE)[1]))
    print(view.port, flush=True)

    def rss_mb():
        with open("/proc/self/statm") as statm:
            return int(statm.read().split()[1]) * os.sysconf("SC_PAGE_SIZE") / 2**20

    for line in sys.stdin:  # "send N": N images of 120 kB; "rss": the resident size
        if line.startswith("send"):
            for k in range(int(line.split()[1])):
                view.image.log(messages.CompressedImage(data=frame, format="jpeg"), log_time=k)
            time.sleep(0.5)
            print("sent", flush=True)
        elif line.startswith("rss"):
            print(f"{rss_mb():.1f}", flush=True)
        elif line.startswith("refused"):
            print(sum(view.gate.refused.values()), flush=True)
    view.close()
""")


class ServingChild:
    def __init__(self, max_clients: int, fd_limit: int = 0):
        self.process = subprocess.Popen(
            [sys.executable, "-c", SERVING_CHILD, str(max_clients), str(fd_limit)],
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            text=True,
        )
        self.port = int(self.process.stdout.readline())
        self.url = f"ws://127.0.0.1:{self.port}"

    def ask(self, line: str) -> str:
        self.process.stdin.write(line + "\n")
        self.process.stdin.flush()
        return self.process.stdout.readline().strip()

    def close(self):
        self.process.stdin.close()
        self.process.wait(timeout=30)


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc")
def test_clients_that_never_read_hold_a_bounded_memory():
    """12 clients subscribed to everything and never reading took the node from 314 MB to
    2.6 GB (the SDK's default backlog of 1024 messages each), not returned after they left.
    """
    child = ServingChild(max_clients=12)
    try:
        child.ask("send 20")
        before = float(child.ask("rss"))
        slow = [subscribe_all(child.url) for _ in range(12)]  # and then never read
        for _ in range(4):
            child.ask("send 300")  # 4 x 300 x 120 kB = 144 MB to each client
        during = float(child.ask("rss"))
        for client in slow:
            client.close()
        assert during - before < 150, (before, during)  # 12 x (16 x 120 kB + 1 MB) = 35 MB
    finally:
        child.close()


def test_the_listener_survives_running_out_of_file_descriptors():
    from dac_ros import live_view

    child = ServingChild(max_clients=4, fd_limit=48)
    try:
        silent = []
        for _ in range(60):  # beyond the child's descriptors: some wait in the kernel's queue
            silent.append(socket.create_connection(("127.0.0.1", child.port), timeout=5))
        time.sleep(live_view.HANDSHAKE_TIMEOUT + 1)  # the gate closes the silent ones
        for sock in silent:
            sock.close()
        client = subscribe_all(child.url)  # new clients are served again
        client.close()
        assert int(child.ask("refused")) >= 1
    finally:
        child.close()


def test_the_node_warns_when_the_view_listens_beyond_loopback(ros_context, capfd):
    from rclpy.parameter import Parameter

    from dac_ros.node import DacNode

    settings = {
        "stats_period": 0.0,
        "live_view.enabled": True,
        "live_view.host": "0.0.0.0",
        "live_view.port": 0,
    }
    node = DacNode(
        context=ros_context,
        namespace="exposed",
        parameter_overrides=[Parameter(k, value=v) for k, v in settings.items()],
    )
    try:
        assert node.live_view is not None
    finally:
        node.stop()
        node.destroy_node()
    log = capfd.readouterr().err
    assert "the live view listens on 0.0.0.0, beyond loopback, with no authentication" in log


def test_loopback_names():
    from dac_ros.live_view import is_loopback

    assert is_loopback("127.0.0.1") and is_loopback("::1") and is_loopback("localhost")
    assert not is_loopback("0.0.0.0") and not is_loopback("192.0.2.4")
