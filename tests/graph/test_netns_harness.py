"""The virtual-host harness itself: DDS traffic crosses the bridge (UDP, not SHM), unplugged
hosts are isolated, and close() leaves nothing behind."""

from __future__ import annotations

import json
import os
import queue
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import IO, Any

import pytest
from netns import SHM_DIR, VirtualHosts, shm_files

VHFactory = Callable[..., VirtualHosts]


class LineReader:
    """Reads a process' stdout in a thread, so a test can wait for a line with a timeout."""

    def __init__(self, stream: IO[str]) -> None:
        self._q: queue.Queue[str | None] = queue.Queue()
        threading.Thread(target=self._run, args=(stream,), daemon=True).start()

    def _run(self, stream: IO[str]) -> None:
        try:
            for line in stream:
                self._q.put(line)
        except (OSError, ValueError):
            pass
        self._q.put(None)

    def json(self, timeout: float) -> dict[str, Any]:
        deadline = time.monotonic() + timeout
        while True:
            try:
                line = self._q.get(timeout=max(0.0, deadline - time.monotonic()))
            except queue.Empty:
                raise AssertionError(f"no JSON line within {timeout} s") from None
            if line is None:
                raise AssertionError("process ended without printing the expected JSON line")
            if line.lstrip().startswith("{"):
                result: dict[str, Any] = json.loads(line)
                return result


def domain_ports(domain_id: int) -> range:
    """RTPS port range of a DDS domain (port base 7400, domain gain 250)."""
    base = 7400 + 250 * domain_id
    return range(base, base + 250)


def own_shm(names: set[str], domain_id: int) -> set[str]:
    """The Fast DDS SHM-transport files (fastrtps_port<N>*, sem.fastrtps_port<N>_mutex) of a domain."""
    ports = domain_ports(domain_id)
    out = set()
    for name in names:
        stem = name.removeprefix("sem.")
        if stem.startswith("fastrtps_port"):
            digits = "".join(c for c in stem.removeprefix("fastrtps_port") if c.isdigit())
            if digits and int(digits) in ports:
                out.add(name)
    return out


def ping_round(ping: subprocess.Popen[str], reader: LineReader, timeout: float) -> dict[str, Any]:
    assert ping.stdin is not None
    ping.stdin.write("round\n")
    ping.stdin.flush()
    return reader.json(timeout)


def test_ping_pong_crosses_the_bridge_over_udp(
    virtual_hosts: VHFactory, ping_peer: list[str], ros_domain_id: int, record_property: Any
) -> None:
    vh = virtual_hosts(2)
    assert vh.address(0) != vh.address(1)
    shm_before = shm_files()
    vh.popen(1, [*ping_peer, "--role", "pong", "--timeout", "60"])
    ping = vh.popen(
        0,
        [*ping_peer, "--role", "ping", "--count", "20", "--timeout", "2.5", "--rounds-from-stdin"],
        stdin=subprocess.PIPE,
    )
    assert ping.stdout is not None
    reader = LineReader(ping.stdout)
    stats0 = vh.link_stats(0), vh.link_stats(1)

    first = ping_round(ping, reader, timeout=30)
    assert first["discovered"], vh.log(ping)
    assert first["ok"], first
    stats1 = vh.link_stats(0), vh.link_stats(1)
    # 20 pings out of h0 and 20 echoes back, each at least one UDP datagram through eth0.
    for before, after in zip(stats0, stats1, strict=True):
        assert after["tx_packets"] - before["tx_packets"] >= 20
        assert after["rx_packets"] - before["rx_packets"] >= 20
    # Only the UDPv4 transport: no Fast DDS shared-memory port of our domain was opened.
    assert own_shm(shm_files() - shm_before, ros_domain_id) == set()

    vh.set_bridge(False)  # the switch is off: with SHM in play the echoes would still arrive
    cut = ping_round(ping, reader, timeout=15)
    assert cut["sent"] > 0
    assert cut["received"] == 0, cut

    vh.set_bridge(True)
    again = ping_round(ping, reader, timeout=15)
    assert again["ok"], again

    assert ping.stdin is not None
    ping.stdin.close()
    assert ping.wait(timeout=10) == 1  # round 2 failed, as intended
    record_property("rtt_median_ms", first["rtt_median_ms"])
    print(f"\nping round trip between namespaces: {json.dumps(first)}")


def test_static_peers_when_multicast_is_dropped(virtual_hosts: VHFactory, ping_peer: list[str]) -> None:
    no_mc = virtual_hosts(2, multicast=False)
    peers = virtual_hosts(2, multicast=False, static_peers=True)
    assert "ROS_STATIC_PEERS" not in no_mc.base_env(0)
    assert peers.base_env(0)["ROS_STATIC_PEERS"] == peers.address(1)
    for vh in (no_mc, peers):
        vh.popen(1, [*ping_peer, "--role", "pong", "--timeout", "60"])
    fails = no_mc.popen(0, [*ping_peer, "--role", "ping", "--count", "5", "--timeout", "1", "--discovery-timeout", "3"])
    done = peers.run(0, [*ping_peer, "--role", "ping", "--count", "10"], timeout=40)
    assert done.returncode == 0, done.stdout + done.stderr  # unicast discovery via ROS_STATIC_PEERS
    assert json.loads(done.stdout.splitlines()[-1])["ok"]
    out, _ = fails.communicate(timeout=30)
    assert fails.returncode == 1, out  # without multicast and static peers nobody is found
    assert not json.loads(out.splitlines()[-1])["discovered"]


def test_unplugged_host_gets_no_answer(virtual_hosts: VHFactory, ping_peer: list[str]) -> None:
    vh = virtual_hosts(3, isolated=[2])
    vh.popen(1, [*ping_peer, "--role", "pong", "--timeout", "60"])
    lonely = vh.popen(2, [*ping_peer, "--role", "ping", "--count", "5", "--timeout", "2", "--discovery-timeout", "4"])
    control = vh.run(0, [*ping_peer, "--role", "ping", "--count", "10"], timeout=40)
    assert control.returncode == 0, control.stdout + control.stderr  # pong is reachable on the bridge
    out, _ = lonely.communicate(timeout=30)
    assert lonely.returncode == 1, out
    result = json.loads(out.splitlines()[-1])
    assert not result["discovered"]
    assert result["received"] == 0


SIGINT_IGNORER = (
    "import signal, time; signal.signal(signal.SIGINT, signal.SIG_IGN); print('up', flush=True); time.sleep(300)"
)


def _root_links() -> set[str]:
    out = subprocess.run(["ip", "-o", "link", "show"], capture_output=True, text=True, check=True).stdout
    return {line.split(":")[1].strip().split("@")[0] for line in out.splitlines()}


def _netns_names() -> set[str]:
    out = subprocess.run(["ip", "netns", "list"], capture_output=True, text=True, check=True).stdout
    return {line.split()[0] for line in out.splitlines() if line.strip()}


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    # A zombie is dead for our purpose (its parent may not have reaped it yet).
    try:
        return Path(f"/proc/{pid}/stat").read_text().split(")")[-1].split()[0] != "Z"
    except OSError:
        return False


def _wait_for(cond: Callable[[], bool], timeout: float) -> bool:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if cond():
            return True
        time.sleep(0.05)
    return cond()


def test_close_leaves_nothing_behind(virtual_hosts: VHFactory, ping_peer: list[str], ros_domain_id: int) -> None:
    links_before = _root_links()
    shm_before = shm_files()
    vh = virtual_hosts(2, term_timeout=1.0)
    tmpdir = vh.tmpdir
    assert set(vh.namespaces) <= _netns_names()

    pong = vh.popen(1, [*ping_peer, "--role", "pong"])
    stubborn = vh.popen(0, [sys.executable, "-c", SIGINT_IGNORER])  # needs the SIGKILL
    assert stubborn.stdout is not None
    assert stubborn.stdout.readline().strip() == "up"
    escaped = vh.popen(0, ["sh", "-c", "setsid sleep 300 & exec sleep 300"])  # left its group
    # A participant with the default transports (SHM too), killed hard: leaves /dev/shm files.
    shm_user = vh.popen(0, [*ping_peer, "--role", "pong"], {"FASTDDS_BUILTIN_TRANSPORTS": "DEFAULT"})
    assert _wait_for(lambda: bool(own_shm(shm_files() - shm_before, ros_domain_id)), 20), vh.log(shm_user)
    os.kill(shm_user.pid, signal.SIGKILL)
    shm_user.wait(timeout=10)
    leftovers = own_shm(shm_files() - shm_before, ros_domain_id)
    assert leftovers
    pids = {pong.pid, stubborn.pid, escaped.pid}
    for h in vh.hosts:
        out = subprocess.run(["ip", "netns", "pids", h.netns], capture_output=True, text=True, check=True).stdout
        pids |= {int(p) for p in out.split()}
    assert len(pids) >= 4  # includes the setsid'ed sleep

    t0 = time.monotonic()
    vh.close()
    assert time.monotonic() - t0 < 15

    assert not set(vh.namespaces) & _netns_names()
    assert not [p for p in pids if _alive(p)]
    assert stubborn.returncode == -signal.SIGKILL
    assert pong.returncode == 0  # ping_peer exits cleanly on SIGINT
    assert _root_links() == links_before  # nothing was ever created in the root namespace
    assert not [n for n in leftovers if (SHM_DIR / n).exists()]
    assert own_shm(shm_files() - shm_before, ros_domain_id) == set()
    assert not tmpdir.exists()
    vh.close()  # idempotent
    with pytest.raises(RuntimeError):
        vh.popen(0, ["true"])
