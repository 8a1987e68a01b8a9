"""Virtual hosts on one machine: Linux network namespaces joined by a bridge.

Each "host" is a network namespace with its own ``lo`` and one veth interface ``eth0``
(address ``10.231.<subnet>.<10+i>/24``).  The other ends of the veths sit in a private
"switch" namespace and are enslaved to a bridge ``br0`` there, so nothing is created in,
or touches, the root namespace's interfaces.  A host can be created *unplugged*
(``isolated``): its veth exists and has an address, but the switch end is not on the bridge.

Processes are started in a host with ``ip netns exec`` and a clean environment, as if a
separate machine ran ``ros2 run``.  ``close()`` (or leaving the ``with`` block) kills every
process that was started (SIGINT, then SIGKILL after a timeout), deletes the veths, the
bridge and all namespaces, and removes the Fast DDS shared-memory files in ``/dev/shm``
that appeared while the harness was open and that no live process still uses.

DDS settings applied to every process (see ``VirtualHosts.base_env``):

* ``FASTDDS_BUILTIN_TRANSPORTS=UDPv4`` (read by Fast DDS >= 2.14 when the participant uses
  its builtin transports).  All namespaces share ``/dev/shm``; with the default transports
  (UDPv4 + SHM) two participants on different virtual hosts could exchange data, and even
  discovery, through shared memory whenever Fast DDS considers them the same host, which
  would defeat the separation.  With UDPv4 only, every byte between hosts crosses the
  bridge (verified by the harness test: with the bridge down, nothing arrives).
* ``ROS_AUTOMATIC_DISCOVERY_RANGE=SUBNET``: in Jazzy's rmw_fastrtps, SUBNET leaves Fast DDS
  at its defaults (SPDP over multicast 239.255.0.1, builtin transports, so the variable
  above is honoured).  LOCALHOST would replace the transports by SHM + UDP with the only
  initial peer 127.0.0.1 and no multicast: nodes in different namespaces would never meet.
  Traffic cannot leave the namespaces anyway (no route out of them).
* optional ``ROS_STATIC_PEERS`` (``static_peers=True``): the addresses of the other attached
  hosts, for the case where multicast is a problem (unicast initial peers; SUBNET still
  announces on the multicast address too).  ``multicast=False`` makes the bridge drop
  multicast (``mcast_flood off`` on its ports) to test exactly that case.

For multicast, every host gets a route 224.0.0.0/4 via ``eth0`` (there is no default route)
and the bridge has multicast snooping off (there is no IGMP querier).  Fast DDS 2.14 picks
the interface itself and works without either, but other DDS implementations and tools may not.
"""

from __future__ import annotations

import contextlib
import itertools
import os
import re
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from types import TracebackType
from typing import IO, Any

__all__ = [
    "SHM_PREFIXES",
    "Host",
    "VirtualHosts",
    "VirtualHostsError",
    "cleanup_stale",
    "namespaces_available",
    "shm_files",
    "shm_in_use",
]

IP = "ip"
SHM_DIR = Path("/dev/shm")
# Files Fast DDS creates in /dev/shm: SHM transport ports (fastrtps_port<N>, *_el), their
# named semaphores (sem.fastrtps_port<N>_mutex) and data-sharing segments (fastrtps_<guid>).
SHM_PREFIXES = ("fastrtps_", "fastdds_", "sem.fastrtps_", "sem.fastdds_")
BRIDGE = "br0"
HOST_IF = "eth0"
MULTICAST_NET = "224.0.0.0/4"
_NAME_RE = re.compile(r"^rtds(\d+)i\d+(?:h\d+|sw)$")
_instances = itertools.count()


class VirtualHostsError(RuntimeError):
    """An ``ip`` command failed while building the virtual network."""


def _ip(*args: str, check: bool = True, timeout: float = 10.0) -> subprocess.CompletedProcess[str]:
    proc = subprocess.run(
        [IP, *args], capture_output=True, text=True, timeout=timeout, check=False, stdin=subprocess.DEVNULL
    )
    if check and proc.returncode != 0:
        raise VirtualHostsError(f"`ip {' '.join(args)}` failed ({proc.returncode}): {proc.stderr.strip()}")
    return proc


def _netns_list() -> set[str]:
    proc = _ip("netns", "list", check=False)
    return {line.split()[0] for line in proc.stdout.splitlines() if line.strip()}


def _netns_pids(name: str) -> list[int]:
    proc = _ip("netns", "pids", name, check=False)
    return [int(tok) for tok in proc.stdout.split() if tok.isdigit()]


def _pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def namespaces_available() -> tuple[bool, str]:
    """Try to create (and delete) a throwaway namespace with a bridge and a veth pair.

    Returns ``(True, "")`` when it works, else ``(False, reason)``.
    """
    if not sys.platform.startswith("linux"):
        return False, f"network namespaces need Linux (platform is {sys.platform})"
    if shutil.which(IP) is None:
        return False, "the `ip` command (iproute2) is not installed"
    if os.geteuid() != 0:
        return False, "creating network namespaces needs root (CAP_SYS_ADMIN and CAP_NET_ADMIN)"
    name = f"rtds{os.getpid()}i{next(_instances)}sw"
    try:
        _ip("netns", "add", name)
    except (VirtualHostsError, OSError, subprocess.TimeoutExpired) as exc:
        return False, f"cannot create a network namespace: {exc}"
    try:
        _ip("-n", name, "link", "set", "lo", "up")
        _ip("-n", name, "link", "add", BRIDGE, "type", "bridge")
        _ip("-n", name, "link", "add", "p0", "type", "veth", "peer", "name", "q0")
        _ip("-n", name, "link", "set", "p0", "master", BRIDGE)
        proc = subprocess.run(
            [IP, "netns", "exec", name, "true"], capture_output=True, text=True, timeout=10, check=False
        )
        if proc.returncode != 0:
            return False, f"cannot run a process in a network namespace: {proc.stderr.strip()}"
    except (VirtualHostsError, OSError, subprocess.TimeoutExpired) as exc:
        return False, f"cannot build a bridge and veth pair in a namespace: {exc}"
    finally:
        _ip("netns", "del", name, check=False)
    return True, ""


def cleanup_stale() -> list[str]:
    """Delete namespaces left by harness runs whose process is gone (e.g. a killed pytest).

    Only names of this module's form (``rtds<pid>i<k>h<i>`` / ``rtds<pid>i<k>sw``) with a dead
    ``<pid>`` are touched; any process still inside them is killed.  Returns the names removed.
    """
    removed: list[str] = []
    for name in sorted(_netns_list()):
        m = _NAME_RE.match(name)
        if m is None or int(m.group(1)) == os.getpid() or _pid_alive(int(m.group(1))):
            continue
        for pid in _netns_pids(name):
            with contextlib.suppress(ProcessLookupError):
                os.kill(pid, signal.SIGKILL)
        if _ip("netns", "del", name, check=False).returncode == 0:
            removed.append(name)
    return removed


def shm_files() -> set[str]:
    """Names of the Fast DDS files currently in /dev/shm."""
    try:
        return {p.name for p in SHM_DIR.iterdir() if p.name.startswith(SHM_PREFIXES)}
    except OSError:
        return set()


def shm_in_use() -> set[str]:
    """Names of /dev/shm files that some live process has open or mapped."""
    used: set[str] = set()
    prefix = str(SHM_DIR) + "/"
    for proc_dir in Path("/proc").iterdir():
        if not proc_dir.name.isdigit():
            continue
        try:
            with open(proc_dir / "maps", encoding="utf-8", errors="replace") as fh:
                for line in fh:
                    idx = line.find(prefix)
                    if idx >= 0:
                        used.add(line[idx + len(prefix) :].strip().removesuffix(" (deleted)"))
        except OSError:
            pass
        try:
            for fd in (proc_dir / "fd").iterdir():
                with contextlib.suppress(OSError):
                    target = os.readlink(fd)
                    if target.startswith(prefix):
                        used.add(target[len(prefix) :])
        except OSError:
            pass
    return used


def _default_venv() -> Path | None:
    if sys.prefix != sys.base_prefix:
        return Path(sys.prefix)
    repo_venv = Path(__file__).resolve().parents[2] / ".venv"
    return repo_venv if (repo_venv / "bin" / "python").exists() else None


@dataclass(frozen=True)
class Host:
    """One virtual host."""

    index: int
    netns: str  # network namespace name
    address: str  # IPv4 address of its eth0 (without prefix length)
    port: str  # name of the veth end on the switch (in the switch namespace)
    attached: bool  # plugged into the bridge


@dataclass
class _Started:
    host: Host
    proc: subprocess.Popen[str]
    argv: list[str]
    log_path: Path | None
    log_file: IO[str] | None = field(default=None, repr=False)


class VirtualHosts:
    """N network-namespace "hosts" on one bridge; a context manager that always cleans up.

    >>> with VirtualHosts(2, domain_id=170) as vh:      # doctest: +SKIP
    ...     pong = vh.popen(1, [python, "ping_peer.py", "--role", "pong"])
    ...     out = vh.run(0, [python, "ping_peer.py", "--role", "ping"], timeout=30)
    """

    def __init__(
        self,
        n: int,
        *,
        domain_id: int = 0,
        isolated: Iterable[int] = (),
        subnet: int = 0,
        static_peers: bool = False,
        multicast: bool = True,
        venv: Path | str | None = None,
        term_timeout: float = 3.0,
    ) -> None:
        if n < 1:
            raise ValueError("need at least one host")
        if not 0 <= subnet <= 255:
            raise ValueError("subnet must be 0..255")
        self.n = n
        self.domain_id = domain_id
        self.static_peers = static_peers
        self.multicast = multicast
        self.term_timeout = term_timeout
        self.venv = Path(venv) if venv is not None else _default_venv()
        iso = set(isolated)
        self.prefix = f"rtds{os.getpid()}i{next(_instances)}"
        self.switch = f"{self.prefix}sw"
        self.bridge = BRIDGE
        self.hosts = [
            Host(i, f"{self.prefix}h{i}", f"10.231.{subnet}.{10 + i}", f"p{i}", i not in iso) for i in range(n)
        ]
        self._started: list[_Started] = []
        self._created: list[str] = []
        self._shm_before: set[str] = set()
        self._opened_at = 0.0
        self.removed_shm: list[str] = []  # /dev/shm files close() removed
        self._tmp: Path | None = None
        self._open = False
        self._closed = False

    # ---------------------------------------------------------------- set-up / tear-down
    def __enter__(self) -> VirtualHosts:
        self.open()
        return self

    def __exit__(
        self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None:
        self.close()

    @property
    def namespaces(self) -> list[str]:
        """All namespace names of this harness (hosts, then the switch)."""
        return [h.netns for h in self.hosts] + [self.switch]

    @property
    def tmpdir(self) -> Path:
        if self._tmp is None:
            raise RuntimeError("VirtualHosts is not open")
        return self._tmp

    def open(self) -> VirtualHosts:
        if self._open:
            return self
        if self._closed:
            raise RuntimeError("VirtualHosts cannot be reopened after close()")
        self._open = True
        self._opened_at = time.time()
        self._shm_before = shm_files()
        self._tmp = Path(tempfile.mkdtemp(prefix=f"{self.prefix}-"))
        try:
            self._build()
        except BaseException:
            self.close()
            raise
        return self

    def _add_netns(self, name: str) -> None:
        _ip("netns", "add", name)
        self._created.append(name)
        _ip("-n", name, "link", "set", "lo", "up")

    def _build(self) -> None:
        sw = self.switch
        self._add_netns(sw)
        # No STP (ports forward at once) and no multicast snooping (no IGMP querier here):
        # SPDP multicast is flooded to every port.
        _ip("-n", sw, "link", "add", BRIDGE, "type", "bridge", "stp_state", "0", "mcast_snooping", "0")
        _ip("-n", sw, "link", "set", BRIDGE, "up")
        for h in self.hosts:
            self._add_netns(h.netns)
            _ip("-n", sw, "link", "add", h.port, "type", "veth", "peer", "name", HOST_IF, "netns", h.netns)
            if h.attached:
                _ip("-n", sw, "link", "set", h.port, "master", BRIDGE)
                if not self.multicast:
                    self._port_mcast_flood(h, False)
            _ip("-n", sw, "link", "set", h.port, "up")
            _ip("-n", h.netns, "addr", "add", f"{h.address}/24", "dev", HOST_IF)
            _ip("-n", h.netns, "link", "set", HOST_IF, "up")
            _ip("-n", h.netns, "route", "add", MULTICAST_NET, "dev", HOST_IF)

    def close(self) -> None:
        """Kill all started processes, delete veths, bridge, namespaces and our new SHM files."""
        if self._closed:
            return
        self._closed = True
        errors: list[str] = []
        self._kill_all()
        # Anything else still inside our namespaces (e.g. a daemonised grandchild) is ours too.
        for name in self._created:
            for pid in _netns_pids(name):
                with contextlib.suppress(ProcessLookupError):
                    os.kill(pid, signal.SIGKILL)
        for h in self.hosts:
            if self.switch in self._created:
                _ip("-n", self.switch, "link", "del", h.port, check=False)
        if self.switch in self._created:
            _ip("-n", self.switch, "link", "del", BRIDGE, check=False)
        for name in reversed(self._created):
            proc = _ip("netns", "del", name, check=False)
            if proc.returncode != 0:
                errors.append(f"netns del {name}: {proc.stderr.strip()}")
        self._created.clear()
        self._remove_new_shm()
        for s in self._started:
            if s.log_file is not None:
                with contextlib.suppress(OSError):
                    s.log_file.close()
        if self._tmp is not None:
            shutil.rmtree(self._tmp, ignore_errors=True)
        if errors:
            raise VirtualHostsError("; ".join(errors))

    def _kill_all(self) -> None:
        live = [s for s in self._started if s.proc.poll() is None]
        for s in live:
            _signal_group(s.proc, signal.SIGINT)
        deadline = time.monotonic() + self.term_timeout
        for s in live:
            with contextlib.suppress(subprocess.TimeoutExpired):
                s.proc.wait(timeout=max(0.0, deadline - time.monotonic()))
        for s in live:
            if s.proc.poll() is None:  # not reaped yet, so its pid is still its group id
                _signal_group(s.proc, signal.SIGKILL)
                with contextlib.suppress(subprocess.TimeoutExpired):
                    s.proc.wait(timeout=5)
        # Group members that outlived their leader are still in our namespaces: close()
        # kills them through `ip netns pids` (safer than killpg on a reaped, reusable pid).
        for s in self._started:
            for stream in (s.proc.stdin, s.proc.stdout, s.proc.stderr):
                if stream is not None:
                    with contextlib.suppress(OSError):
                        stream.close()

    def _remove_new_shm(self) -> None:
        # Fast DDS leaves these behind when a participant is killed (and always leaves its
        # port semaphores).  Remove those that appeared since open() and that no live process
        # has open or mapped; files of other, concurrently running DDS processes are in use.
        new = shm_files() - self._shm_before
        if not new:
            return
        in_use = shm_in_use()
        for name in sorted(new - in_use):
            path = SHM_DIR / name
            with contextlib.suppress(FileNotFoundError):
                if path.stat().st_ctime >= self._opened_at - 1.0:
                    path.unlink()
                    self.removed_shm.append(name)

    # ---------------------------------------------------------------- hosts and links
    def host(self, host: int | str | Host) -> Host:
        if isinstance(host, Host):
            return host
        if isinstance(host, int):
            return self.hosts[host]
        for h in self.hosts:
            if host in (h.netns, h.address):
                return h
        raise KeyError(host)

    def address(self, host: int | str | Host) -> str:
        return self.host(host).address

    def set_bridge(self, up: bool) -> None:
        """Switch the bridge off (no frame crosses between hosts) or on again."""
        _ip("-n", self.switch, "link", "set", BRIDGE, "up" if up else "down")

    def set_link(self, host: int | str | Host, up: bool) -> None:
        """Unplug (``up=False``) or re-plug one host's cable at the switch end."""
        _ip("-n", self.switch, "link", "set", self.host(host).port, "up" if up else "down")

    def _port_mcast_flood(self, h: Host, on: bool) -> None:
        _ip("-n", self.switch, "link", "set", h.port, "type", "bridge_slave", "mcast_flood", "on" if on else "off")

    def set_multicast(self, on: bool) -> None:
        """Let the bridge forward multicast (the default) or drop it (SPDP multicast then
        never crosses; only unicast discovery, e.g. ``static_peers=True``, finds peers)."""
        self.multicast = on
        for h in self.hosts:
            if h.attached:
                self._port_mcast_flood(h, on)

    def link_stats(self, host: int | str | Host) -> dict[str, int]:
        """rx/tx packet and byte counters of the host's eth0 (from inside its namespace)."""
        h = self.host(host)
        base = Path("/sys/class/net") / HOST_IF / "statistics"
        keys = ("rx_packets", "tx_packets", "rx_bytes", "tx_bytes")
        script = "; ".join(f"cat {base / k}" for k in keys)
        proc = subprocess.run(
            [IP, "netns", "exec", h.netns, "sh", "-c", script],
            capture_output=True,
            text=True,
            timeout=10,
            check=True,
        )
        return dict(zip(keys, (int(v) for v in proc.stdout.split()), strict=True))

    # ---------------------------------------------------------------- processes
    def base_env(self, host: int | str | Host) -> dict[str, str]:
        """The clean environment a process on ``host`` gets (before the caller's additions)."""
        h = self.host(host)
        path = ["/usr/local/sbin", "/usr/local/bin", "/usr/sbin", "/usr/bin", "/sbin", "/bin"]
        env = {
            "HOME": os.environ.get("HOME", "/root"),
            "LANG": "C.UTF-8",
            "PYTHONUNBUFFERED": "1",
            "ROS_DOMAIN_ID": str(self.domain_id),
            "RMW_IMPLEMENTATION": "rmw_fastrtps_cpp",
            "ROS_AUTOMATIC_DISCOVERY_RANGE": "SUBNET",
            "FASTDDS_BUILTIN_TRANSPORTS": "UDPv4",
            "ROS_LOG_DIR": str(self.tmpdir / "ros_log" / f"h{h.index}"),
            "RTDS_VHOST": h.netns,
            "RTDS_VHOST_ADDR": h.address,
        }
        if self.venv is not None:
            env["VIRTUAL_ENV"] = str(self.venv)
            path.insert(0, str(self.venv / "bin"))
        env["PATH"] = ":".join(path)
        if self.static_peers:
            peers = [o.address for o in self.hosts if o.attached and o.index != h.index]
            if peers:
                env["ROS_STATIC_PEERS"] = ";".join(peers)
        return env

    def popen(
        self,
        host: int | str | Host,
        argv: Sequence[str],
        env: Mapping[str, str] | None = None,
        *,
        stdin: int | IO[Any] | None = subprocess.DEVNULL,
        stdout: int | IO[Any] | None = subprocess.PIPE,
        stderr: int | IO[Any] | None = None,
        cwd: str | Path | None = None,
    ) -> subprocess.Popen[str]:
        """Start ``argv`` inside ``host`` (``ip netns exec``) with ``base_env`` plus ``env``.

        ``stderr`` defaults to a log file in the harness' temporary directory (read it with
        ``log(proc)``).  The process leads its own process group, so ``close()`` can kill it
        together with its children.
        """
        if not self._open or self._closed:
            raise RuntimeError("VirtualHosts is not open")
        h = self.host(host)
        full_env = self.base_env(h)
        if env:
            full_env.update(env)
        Path(full_env["ROS_LOG_DIR"]).mkdir(parents=True, exist_ok=True)
        log_path: Path | None = None
        log_file: IO[str] | None = None
        if stderr is None:
            log_path = self.tmpdir / f"proc{len(self._started)}-h{h.index}.stderr"
            log_file = open(log_path, "w", encoding="utf-8")  # noqa: SIM115 (closed in close())
            stderr = log_file
        cmd = [IP, "netns", "exec", h.netns, *argv]
        proc = subprocess.Popen(
            cmd,
            env=full_env,
            stdin=stdin,
            stdout=stdout,
            stderr=stderr,
            cwd=cwd,
            text=True,
            start_new_session=True,
        )
        self._started.append(_Started(h, proc, list(argv), log_path, log_file))
        return proc

    def run(
        self,
        host: int | str | Host,
        argv: Sequence[str],
        env: Mapping[str, str] | None = None,
        *,
        timeout: float,
        input: str | None = None,
    ) -> subprocess.CompletedProcess[str]:
        """Run to completion with a hard timeout (SIGKILL of the whole group when it expires)."""
        proc = self.popen(host, argv, env, stdin=subprocess.PIPE if input is not None else subprocess.DEVNULL)
        try:
            out, _ = proc.communicate(input=input, timeout=timeout)
        except subprocess.TimeoutExpired:
            _signal_group(proc, signal.SIGKILL)
            out, _ = proc.communicate(timeout=5)
            raise subprocess.TimeoutExpired(proc.args, timeout, output=out, stderr=self.log(proc)) from None
        return subprocess.CompletedProcess(proc.args, proc.returncode, out, self.log(proc))

    def stop(self, proc: subprocess.Popen[str], timeout: float | None = None) -> int:
        """SIGINT ``proc``'s group, SIGKILL it after ``timeout``; returns the exit code."""
        if proc.poll() is None:
            _signal_group(proc, signal.SIGINT)
            try:
                proc.wait(timeout=self.term_timeout if timeout is None else timeout)
            except subprocess.TimeoutExpired:
                _signal_group(proc, signal.SIGKILL)
                proc.wait(timeout=5)
        return int(proc.returncode)

    def log(self, proc: subprocess.Popen[str]) -> str:
        """What ``proc`` wrote to its stderr log so far ('' if stderr was redirected)."""
        for s in self._started:
            if s.proc is proc and s.log_path is not None:
                with contextlib.suppress(OSError):
                    return s.log_path.read_text(encoding="utf-8", errors="replace")
        return ""

    @property
    def processes(self) -> list[subprocess.Popen[str]]:
        return [s.proc for s in self._started]


def _signal_group(proc: subprocess.Popen[str], sig: signal.Signals) -> None:
    # start_new_session=True: the child's pid is its process-group id.
    with contextlib.suppress(ProcessLookupError, PermissionError):
        os.killpg(proc.pid, sig)
