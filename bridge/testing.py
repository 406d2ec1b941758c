"""Helpers for tests and scripts: run a bridge process on free loopback ports, and talk to it.

``BridgeProcess`` starts ``python -m bridge`` (the same code as ``taichi-sail bridge``)
with links on port 0, reads the ports it reports on stderr and always ends the process.
"""

from __future__ import annotations

import os
import re
import subprocess
import sys
import threading
import time

from pymavlink import mavutil
from pymavlink.dialects.v20 import ardupilotmega as mavlink

LINK_LINE = re.compile(r"bridge: link (tcpin|udpin|udpout):([^:]+):(\d+)")


class BridgeProcess:
    def __init__(self, *args: str, links=("tcpin:127.0.0.1:0",), start_timeout: float = 60.0, env=None):
        cmd = [sys.executable, "-m", "bridge"]
        for link in links:
            cmd += ["--link", link]
        cmd += list(args)
        self.cmd = cmd
        self.lines: list[str] = []
        self.ports: dict[str, list[int]] = {}
        self.proc = subprocess.Popen(cmd, stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                                     text=True, env=env or dict(os.environ))
        deadline = time.monotonic() + start_timeout
        ready = False
        while time.monotonic() < deadline:
            line = self.proc.stderr.readline()
            if not line:
                break
            self.lines.append(line.rstrip("\n"))
            m = LINK_LINE.search(line)
            if m:
                self.ports.setdefault(m.group(1), []).append(int(m.group(3)))
            if line.strip() == "bridge: ready":
                ready = True
                break
        if not ready:
            self.stop()
            raise RuntimeError("bridge did not start:\n" + "\n".join(self.lines))
        self._drain = threading.Thread(target=self._read_rest, daemon=True)
        self._drain.start()

    def _read_rest(self):
        for line in self.proc.stderr:
            self.lines.append(line.rstrip("\n"))

    @property
    def tcp_port(self) -> int:
        return self.ports["tcpin"][0]

    def connect(self, source_system: int = 255, kind: str = "tcpin", **kwargs):
        """A pymavlink connection to the bridge (TCP by default)."""
        port = self.ports[kind][0]
        scheme = "tcp" if kind == "tcpin" else "udpout"
        conn = mavutil.mavlink_connection(f"{scheme}:127.0.0.1:{port}", source_system=source_system,
                                          source_component=190, autoreconnect=False, **kwargs)
        return conn

    def stop(self) -> int:
        if self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(15)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(5)
        if getattr(self, "_drain", None) is not None:
            self._drain.join(5)
        return self.proc.returncode

    def log(self) -> str:
        return "\n".join(self.lines)

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.stop()


def recv(conn, kind, timeout: float = 5.0, cond=None):
    """The next message of a type (or list of types) that satisfies ``cond``, or None by ``timeout``."""
    deadline = time.monotonic() + timeout
    while True:
        left = deadline - time.monotonic()
        if left <= 0:
            return None
        m = conn.recv_match(type=kind, blocking=True, timeout=min(left, 0.5))
        if m is not None and (cond is None or cond(m)):
            return m


def command(conn, cmd: int, *params, timeout: float = 5.0, target=(1, 1)):
    """Send COMMAND_LONG and return its COMMAND_ACK (or None)."""
    p = list(params) + [0.0] * (7 - len(params))
    conn.mav.command_long_send(target[0], target[1], cmd, 0, *p)
    return recv(conn, "COMMAND_ACK", timeout, cond=lambda m: m.command == cmd)


def drain(conn) -> int:
    """Read and drop whatever is already waiting, so a measurement starts from now."""
    n = 0
    while conn.recv_match(blocking=False) is not None:
        n += 1
    return n


def count_messages(conn, kinds, seconds: float) -> dict:
    """How many of each message type arrive in ``seconds`` of wall time (and the ATTITUDE time span)."""
    drain(conn)
    counts = {k: 0 for k in kinds}
    first = last = None
    deadline = time.monotonic() + seconds
    while time.monotonic() < deadline:
        m = conn.recv_match(blocking=True, timeout=0.1)
        if m is None:
            continue
        t = m.get_type()
        if t in counts:
            counts[t] += 1
        if t == "ATTITUDE":
            first = m.time_boot_ms if first is None else first
            last = m.time_boot_ms
    counts["attitude_span_s"] = (last - first) / 1000.0 if first is not None else 0.0
    return counts


def upload(conn, waypoints, home, mission_type=0, use_int=True):
    """Upload home + waypoints ((lat, lon) deg) and return the final MISSION_ACK type."""
    items = [home] + list(waypoints)
    conn.mav.mission_count_send(1, 1, len(items), mission_type)
    deadline = time.monotonic() + 10
    while time.monotonic() < deadline:
        m = recv(conn, ["MISSION_REQUEST_INT", "MISSION_REQUEST", "MISSION_ACK"], 2)
        if m is None:
            continue
        if m.get_type() == "MISSION_ACK":
            return m.type
        lat, lon = items[m.seq]
        conn.mav.mission_item_int_send(1, 1, m.seq, mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
                                       mavlink.MAV_CMD_NAV_WAYPOINT, 0, 1, 0, 0, 0, 0, int(lat * 1e7), int(lon * 1e7),
                                       0, mission_type)
    return None


def download(conn, mission_type=0):
    conn.mav.mission_request_list_send(1, 1, mission_type)
    count = recv(conn, "MISSION_COUNT", 3).count
    items = []
    for seq in range(count):
        conn.mav.mission_request_int_send(1, 1, seq, mission_type)
        items.append(recv(conn, "MISSION_ITEM_INT", 3, cond=lambda m, s=seq: m.seq == s))
    conn.mav.mission_ack_send(1, 1, 0, mission_type)
    return items
