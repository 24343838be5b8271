"""A live run replayed on a manual clock, in one thread and without waiting: the simulated
flight's telemetry fed to a connection-less link at its recorded times (plus a link latency),
its video released in step with the vehicle clock, the session's waits on the same clock."""

from pathlib import Path

from builders import tlog_records

from fieldcount.live import LiveOptions, LiveSession
from fieldcount.telemetry.live import FedLink
from fieldcount.timeutil import ManualClock
from fieldcount.video.live import ReplayFrames

# the radio link's latency: host receive time = vehicle time + this
LINK_LATENCY_S = 0.03


class ClockedReplay:
    """Feeds the .tlog records in [t_from, t_to) (UTC, their receive times) whose host time has
    come; ``edit(t, packet) -> datagrams`` changes, drops or adds datagrams like the UDP
    replay's."""

    def __init__(self, data: bytes, link: FedLink, t_from: float, t_to: float, edit=None):
        self.data, self.link, self.edit = data, link, edit
        self.recs = [(t, a, b) for t, a, b in tlog_records(data) if t_from <= t < t_to]
        self.i = 0

    def __call__(self, now: float) -> None:
        while self.i < len(self.recs) and self.recs[self.i][0] + LINK_LATENCY_S <= now:
            t, a, b = self.recs[self.i]
            pkt = self.data[a + 8 : b]
            for d in self.edit(t, pkt) if self.edit is not None else [pkt]:
                self.link.feed(d, t + LINK_LATENCY_S)
            self.i += 1


def clocked_session(
    flight, out_dir: Path, *, edit=None, lead_s: float = 4.0, sysid: int | None = 1, **opts
) -> tuple[LiveSession, FedLink, ManualClock]:
    """A session over the flight's telemetry from ``lead_s`` before its video to 2 s after,
    and its video, on a manual clock (run it with ``.run()``)."""
    folder, meta = flight
    v0 = meta["video"]["start_unix_s"]
    v1 = v0 + meta["video"]["duration_s"]
    clock = ManualClock(v0 - lead_s)
    link = FedLink("replay", out_dir / "telemetry.tlog", sysid=sysid, host_clock=clock)
    frames = ReplayFrames(folder / "flight.mp4", v0, link.clock.vehicle_now, queue_size=12)
    clock.on_advance(
        ClockedReplay((folder / "flight.tlog").read_bytes(), link, v0 - lead_s, v1 + 2.0, edit)
    )
    clock.on_advance(frames.tick)
    opt = LiveOptions(
        mavlink="replay",
        video=str(folder / "flight.mp4"),
        camera=str(folder / "camera.toml"),
        out_dir=out_dir,
        realtime=True,
        video_start=meta["video"]["start_utc"],
        status_port=opts.pop("status_port", None),
        publish_s=0.5,
        sysid=sysid,
        **opts,
    )
    return LiveSession(opt, clock=clock, link=link, frames=frames), link, clock
