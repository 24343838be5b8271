"""Live telemetry: MAVLink over any pymavlink connection, recorded and turned into poses.

``LiveLink`` is a thread that receives MAVLink (``udpin:``, ``udpout:``, ``tcp:``, serial...),
keeps the packets of the vehicle (the first autopilot that sends a HEARTBEAT, or ``sysid``),
appends each to ``telemetry.tlog`` (the .tlog format: 8-byte receive time, then the packet), and
keeps the last ``window_s`` seconds in memory. ``trajectory()`` decodes that window with the
post-flight .tlog reader, so live geotags use the same clock rules as post-flight ones (UTC from
SYSTEM_TIME per boot, reboots split). Garbage datagrams, packets of other systems and reboots
are counted, never fatal. Messages for the ground station (NAMED_VALUE_INT, STATUSTEXT) are
queued and sent by the same thread on the same link.

``LiveClock`` estimates the offset between this computer's clock (frames are stamped on it when
they arrive) and the vehicle's UTC: from TIMESYNC round trips where the autopilot answers them,
else the minimum-latency method over the recent messages (the lowest observed lag is the link's
own latency plus the offset).
"""

from __future__ import annotations

import collections
import os
import struct
import threading
import time
import warnings
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, BinaryIO

import numpy as np

from ..errors import TelemetryError
from ..timeutil import SYSTEM_CLOCK, Clock
from .tlog import scan_tlog_bytes, trajectory_from_scan
from .trajectory import Trajectory

__all__ = ["BootTracker", "FedLink", "LiveClock", "LiveLink", "LinkStats"]

_GCS, _INVALID_AUTOPILOT = 6, 8
_ONBOARD_COMPUTER = 191  # MAV_COMP_ID_ONBOARD_COMPUTER
TIMESYNC_EVERY_S = 2.0  # a TIMESYNC request this often: the offset follows the clocks' drift
RECORD_FLUSH_S = 0.5  # telemetry.tlog flushed this often: a crash loses at most this much


class LiveClock:
    """Host clock minus vehicle UTC (s), estimated continuously (see module doc)."""

    def __init__(self, window_s: float = 30.0, host_clock: Clock = SYSTEM_CLOCK):
        self.window_s = window_s
        self.host_clock = host_clock
        self._lags: collections.deque[tuple[float, float]] = collections.deque()
        self._sync: collections.deque[float] = collections.deque(maxlen=9)
        self.boot_to_utc: float | None = None
        self.latest_vehicle_utc: float | None = None  # the newest vehicle time heard
        self.latest_host: float | None = None  # when it was heard

    def add_system_time(self, time_boot_ms: int, time_unix_usec: int) -> None:
        """A SYSTEM_TIME: the boot clock's offset to UTC."""
        if time_unix_usec > 0:
            self.boot_to_utc = time_unix_usec / 1e6 - time_boot_ms / 1000.0

    def reset_boot(self) -> None:
        """The autopilot rebooted: its boot clock no longer maps to UTC as before."""
        self.boot_to_utc = None
        self.latest_vehicle_utc = None
        self._lags.clear()
        self._sync.clear()

    def vehicle_utc(self, time_boot_ms: int) -> float | None:
        """A boot time in the vehicle's UTC (None before a SYSTEM_TIME)."""
        return None if self.boot_to_utc is None else time_boot_ms / 1000.0 + self.boot_to_utc

    def add_message(self, t_host: float, time_boot_ms: int) -> None:
        """A message with ``time_boot_ms`` received at ``t_host``."""
        v = self.vehicle_utc(time_boot_ms)
        if v is None:
            return
        if self.latest_vehicle_utc is None or v > self.latest_vehicle_utc:
            self.latest_vehicle_utc, self.latest_host = v, t_host
        self._lags.append((t_host, t_host - v))
        while self._lags and self._lags[0][0] < t_host - self.window_s:
            self._lags.popleft()

    def add_timesync(self, t_sent_host: float, t_reply_host: float, vehicle_boot_s: float) -> None:
        """A TIMESYNC round trip: the vehicle's boot time at the midpoint of the exchange."""
        v = self.vehicle_utc(int(vehicle_boot_s * 1000))
        if v is None or t_reply_host - t_sent_host > 1.0:  # a slow round trip says little
            return
        self._sync.append((t_sent_host + t_reply_host) / 2 - (v + vehicle_boot_s % 0.001))

    def vehicle_now(self, t_host: float | None = None) -> float | None:
        """The vehicle's clock now, carried on from the newest message heard (it keeps running
        through a telemetry silence)."""
        if self.latest_vehicle_utc is None or self.latest_host is None:
            return None
        now = self.host_clock.now() if t_host is None else t_host
        return self.latest_vehicle_utc + (now - self.latest_host)

    @property
    def method(self) -> str:
        if self._sync:
            return "timesync"
        return "min_latency" if self._lags else "none"

    @property
    def host_minus_vehicle_s(self) -> float | None:
        """Add to a vehicle UTC time to get this computer's clock; None until known."""
        if self._sync:
            return float(np.median(self._sync))
        if self._lags:
            return float(min(lag for _, lag in self._lags))
        return None


# a packet's boot clock (host time - time_boot_ms) within this of the locked boot's: same boot
# (wider than the link's latency bursts)
BOOT_TOLERANCE_S = 3.0
# a new boot clock is a reboot only once the old one has been silent this long (an autopilot
# streams attitude at 4 Hz or more; a second vehicle with our system id keeps both speaking)
REBOOT_SILENCE_S = 1.0
# packets of an unconfirmed boot clock held back at most this long, then counted as foreign
HOLD_S = 5.0


def udp_port_in_use(url: str) -> str | None:
    """For a ``udpin:HOST:PORT`` (or ``udp:``) link, a one-line reason when another process
    holds that port; else None. pymavlink binds with SO_REUSEADDR, so a second listener would
    share the port and take half the packets: a plain bind first tells."""
    import socket

    kind, _, rest = url.partition(":")
    if kind not in ("udpin", "udp"):
        return None
    host, _, port = rest.rpartition(":")
    try:
        addr = (host or "0.0.0.0", int(port))
    except ValueError:
        return None  # pymavlink names the bad address itself
    probe = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        probe.bind(addr)
        # A process forked by another thread (any subprocess) holds a copy of the probe until
        # it execs; marked reusable now, that copy cannot refuse pymavlink's bind after close.
        probe.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
    except OSError as exc:
        return f"{url}: UDP port {addr[1]} is in use by another process ({exc.strerror})"
    finally:
        probe.close()
    return None


class BootTracker:
    """Which boot of the locked vehicle a packet belongs to, from its ``time_boot_ms``.

    ``classify(t_host, time_boot_ms)`` says ``current`` (the locked boot), ``other`` (another
    clock: a second vehicle with the same system id, or a reboot not yet confirmed) or
    ``reboot`` (that other clock is now the vehicle's: the locked one has been silent for
    ``REBOOT_SILENCE_S`` while it spoke). Pure: the caller holds and replays packets."""

    def __init__(self) -> None:
        self.offset_s: float | None = None  # host time - boot time of the locked boot
        self.last_current: float | None = None
        self.candidate_s: float | None = None

    def is_current(self, t_host: float, time_boot_ms: int) -> bool:
        """Whether a packet's clock is the locked boot's (no state change)."""
        obs = t_host - time_boot_ms / 1000.0
        return self.offset_s is not None and abs(obs - self.offset_s) <= BOOT_TOLERANCE_S

    def classify(self, t_host: float, time_boot_ms: int) -> str:
        """'current', 'reboot' or 'other' for a packet with this boot time at ``t_host``."""
        obs = t_host - time_boot_ms / 1000.0
        if self.offset_s is None:
            self.offset_s, self.last_current = obs, t_host
            return "current"
        if self.is_current(t_host, time_boot_ms):
            self.offset_s += 0.05 * (obs - self.offset_s)
            self.last_current = t_host
            return "current"
        if self.candidate_s is None or abs(obs - self.candidate_s) > BOOT_TOLERANCE_S:
            self.candidate_s = obs
        silent = t_host - (self.last_current or t_host)
        if silent >= REBOOT_SILENCE_S:
            self.offset_s, self.last_current, self.candidate_s = obs, t_host, None
            return "reboot"
        return "other"


@dataclass
class LinkStats:
    """Counts of a live link: packets kept, damaged, foreign, reboots, sent; the last receive."""

    packets: int = 0
    bad_data: int = 0
    foreign: int = 0  # other systems, or our system id from another vehicle (identity, clock)
    reboots: int = 0
    sent: int = 0
    last_rx_host: float | None = None
    counts: dict[str, int] = field(default_factory=dict)


class LiveLink(threading.Thread):
    """The MAVLink receiver thread (see module doc)."""

    def __init__(
        self,
        url: str,
        record_path: str | Path,
        *,
        sysid: int | None = None,
        window_s: float = 120.0,
        timesync: bool = True,
        host_clock: Clock = SYSTEM_CLOCK,
    ):
        super().__init__(name="fieldcount-mavlink", daemon=True)
        self.url = url
        self.record_path = Path(record_path)
        self.sysid = sysid
        self.window_s = window_s
        self.timesync = timesync
        self.host_clock = host_clock
        self.clock = LiveClock(host_clock=host_clock)
        self.stats = LinkStats()
        self.home: tuple[float, float, float] | None = None
        self.error: str | None = None
        self._window: collections.deque[tuple[float, bytes]] = collections.deque()
        self._lock = threading.Lock()
        self._outbox: collections.deque = collections.deque(maxlen=100)
        self._halt = threading.Event()
        self._ready = threading.Event()
        self._boot = BootTracker()
        self._identity: tuple[int, int] | None = None  # the HEARTBEAT's (autopilot, type)
        self._held: collections.deque[tuple[float, Any]] = collections.deque(maxlen=2000)
        self._ts_pending: dict[int, float] = {}
        self._traj: Trajectory | None = None
        self._traj_at = 0.0
        self._traj_packets = -1
        self._rec: BinaryIO | None = None
        self._parser: Any = None  # for ``feed``

    # -- the thread ----------------------------------------------------------------------
    def run(self) -> None:
        """The receiver thread: packets from the connection until ``stop``."""
        from pymavlink import mavutil

        busy = udp_port_in_use(self.url)
        if busy:
            self.error = busy
            self._ready.set()
            return
        try:
            conn = mavutil.mavlink_connection(
                self.url,
                source_system=self.sysid or 1,
                source_component=_ONBOARD_COMPUTER,
                robust_parsing=True,
                autoreconnect=True,
            )
        except Exception as exc:  # pymavlink raises bare OSError, ValueError, SerialException
            self.error = f"{self.url}: cannot open the MAVLink connection ({exc})"
            self._ready.set()
            return
        self._ready.set()
        rec = self._record()
        last_flush = last_ts = self.host_clock.now()
        try:
            while not self._halt.is_set():
                try:
                    msg = conn.recv_match(blocking=True, timeout=0.1)
                except (OSError, ValueError, struct.error):
                    msg = None  # a damaged datagram; robust parsing goes on
                    self.stats.bad_data += 1
                now = self.host_clock.now()
                self._send_queued(conn, now)
                if self.timesync and self.sysid is not None and now - last_ts > TIMESYNC_EVERY_S:
                    ns = time.time_ns()
                    self._ts_pending[ns] = now
                    self._outbox.append(("timesync", 0, ns))
                    last_ts = now
                if msg is not None:
                    self._handle(msg, now, rec, conn)
                if now - last_flush > RECORD_FLUSH_S:
                    rec.flush()
                    last_flush = now
        finally:
            self.close()
            conn.close()

    def _record(self) -> BinaryIO:
        """The append-only telemetry.tlog, opened on first use."""
        if self._rec is None:
            self.record_path.parent.mkdir(parents=True, exist_ok=True)
            self._rec = open(self.record_path, "ab")  # noqa: SIM115 (closed by close())
        return self._rec

    def close(self) -> None:
        """Flush the recorded telemetry to the disk and close it."""
        if self._rec is not None:
            self._rec.flush()
            os.fsync(self._rec.fileno())
            self._rec.close()
            self._rec = None

    def feed(self, datagram: bytes, t_host: float) -> None:
        """Receive a datagram at host time ``t_host`` without a connection (a replay, a test):
        the same checks, record and clock as packets from the thread; nothing is sent."""
        if self._parser is None:
            from pymavlink.dialects.v20 import ardupilotmega as mavlink

            self._parser = mavlink.MAVLink(None)
            self._parser.robust_parsing = True
        try:
            msgs = self._parser.parse_buffer(datagram) or []
        except (ValueError, struct.error):
            self.stats.bad_data += 1
            return
        for msg in msgs:
            self._handle(msg, t_host, self._record(), None)

    def outbox(self) -> list[tuple]:
        """Take the messages queued for the ground station (``feed`` mode sends nothing)."""
        out = list(self._outbox)
        self._outbox.clear()
        return out

    def _send_queued(self, conn, now: float) -> None:
        while self._outbox:
            kind, *args = self._outbox.popleft()
            try:
                if kind == "timesync":
                    conn.mav.timesync_send(args[0], args[1])
                elif kind == "named_int":
                    conn.mav.named_value_int_send(
                        int(now * 1000) & 0xFFFFFFFF, args[0].encode()[:10], int(args[1])
                    )
                elif kind == "text":
                    conn.mav.statustext_send(6, args[0].encode()[:50])  # MAV_SEVERITY_INFO
                self.stats.sent += 1
            except (OSError, ValueError, AttributeError):
                return  # no peer yet (udpin before the first packet): try again later

    def _handle(self, msg, now: float, rec, conn) -> None:
        mtype = msg.get_type()
        if mtype == "BAD_DATA":
            self.stats.bad_data += 1
            return
        sid = msg.get_srcSystem()
        vehicle_beat = (
            mtype == "HEARTBEAT" and msg.autopilot != _INVALID_AUTOPILOT and msg.type != _GCS
        )
        if self.sysid is None:
            if vehicle_beat:
                self.sysid = sid
                if conn is not None:
                    conn.mav.srcSystem = sid  # speak as a component of the vehicle
            else:
                return  # nothing is kept before the vehicle has said who it is
        if sid != self.sysid:
            self.stats.foreign += 1
            return
        if vehicle_beat and msg.get_srcComponent() == 1:
            ident = (int(msg.autopilot), int(msg.type))
            if self._identity is None:
                self._identity = ident
            elif ident != self._identity:
                self.stats.foreign += 1  # another vehicle with our system id
                return
        tb = getattr(msg, "time_boot_ms", None)
        if tb is not None:
            verdict = self._boot.classify(now, tb)
            if verdict == "other":
                if len(self._held) == self._held.maxlen:
                    self.stats.foreign += 1  # the oldest held packet falls out
                self._held.append((now, msg))
                while self._held and self._held[0][0] < now - HOLD_S:
                    self._held.popleft()
                    self.stats.foreign += 1
                return
            if verdict == "reboot":
                self.stats.reboots += 1
                self.clock.reset_boot()
                held = list(self._held)
                self._held.clear()
                for t_h, m in held:  # the new boot's first packets, in order
                    if self._boot.is_current(t_h, m.time_boot_ms):
                        self._keep(m, t_h, rec, tb=m.time_boot_ms)
                    else:
                        self.stats.foreign += 1
        self._keep(msg, now, rec, tb=tb)

    def _keep(self, msg, now: float, rec, tb: int | None) -> None:
        """Record a packet of the vehicle and feed the clock and the home position."""
        mtype = msg.get_type()
        if mtype == "SYSTEM_TIME":
            self.clock.add_system_time(msg.time_boot_ms, msg.time_unix_usec)
        elif mtype == "TIMESYNC" and msg.tc1 != 0 and msg.ts1 in self._ts_pending:
            self.clock.add_timesync(self._ts_pending.pop(msg.ts1), now, msg.tc1 / 1e9)
        elif mtype == "HOME_POSITION" and self.home is None and (msg.latitude or msg.longitude):
            self.home = (msg.latitude / 1e7, msg.longitude / 1e7, msg.altitude / 1000.0)
        elif mtype == "GLOBAL_POSITION_INT" and self.home is None and (msg.lat or msg.lon):
            self.home = (msg.lat / 1e7, msg.lon / 1e7, (msg.alt - msg.relative_alt) / 1000.0)
        if tb is not None:
            self.clock.add_message(now, tb)
        record = struct.pack(">Q", int(now * 1e6)) + msg.get_msgbuf()
        rec.write(record)
        with self._lock:
            self._window.append((now, record))
            while self._window and self._window[0][0] < now - self.window_s:
                self._window.popleft()
        st = self.stats
        st.packets += 1
        st.last_rx_host = now
        st.counts[mtype] = st.counts.get(mtype, 0) + 1

    # -- for the other threads -----------------------------------------------------------------
    def wait_ready(self, timeout: float = 10.0) -> None:
        """Until the connection is open; raises TelemetryError if it could not be."""
        self._ready.wait(timeout)
        if self.error:
            raise TelemetryError(self.error)

    def stop(self) -> None:
        """Stop the receiver thread."""
        self._halt.set()

    def send_named_int(self, name: str, value: int) -> None:
        """Queue a NAMED_VALUE_INT for the ground station."""
        self._outbox.append(("named_int", name, value))

    def send_text(self, text: str) -> None:
        """Queue a STATUSTEXT for the ground station."""
        self._outbox.append(("text", text))

    def age_s(self, now: float | None = None) -> float | None:
        """Seconds since the vehicle's last packet (None: none yet)."""
        t = self.stats.last_rx_host
        return None if t is None else (self.host_clock.now() if now is None else now) - t

    def trajectory(self, max_age_s: float = 0.25) -> Trajectory | None:
        """The poses of the recent window (rebuilt when older than ``max_age_s`` and a packet
        has come since); None while there is not yet a position and an attitude."""
        now = self.host_clock.now()
        if self._traj is not None and (
            now - self._traj_at < max_age_s or self._traj_packets == self.stats.packets
        ):
            return self._traj
        packets = self.stats.packets
        with self._lock:
            data = b"".join(r for _, r in self._window)
        if not data or self.home is None:
            return None
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")  # the clock caveats are in the status instead
                traj = trajectory_from_scan(
                    scan_tlog_bytes(data, str(self.record_path)), self.sysid, home=self.home
                )
        except TelemetryError:
            return None
        self._traj, self._traj_at, self._traj_packets = traj, now, packets
        return traj


class FedLink(LiveLink):
    """A link without a connection: datagrams arrive through ``feed`` (a recorded stream
    replayed on a manual clock, a test); everything else is ``LiveLink``'s: the vehicle's
    identity, the record, the clock, the trajectory. What it would send collects in
    ``outbox()``."""

    def start(self) -> None:
        """Ready at once: there is no connection to open."""
        self._ready.set()

    def join(self, timeout: float | None = None) -> None:
        """Nothing to wait for."""
        pass

    def stop(self) -> None:
        """Close the record."""
        self._halt.set()
        self.close()
