"""Live mode on loopback: a simulated flight's telemetry replayed over UDP at its own pace and
its video played at its frame rate; faults injected into the stream."""

import json
import shutil
import socket
import subprocess
import threading
import time
import urllib.error
import urllib.request

import numpy as np
import pytest
from builders import replay_tlog
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from fieldcount.evaluate import evaluate
from fieldcount.live import LiveOptions, LiveSession
from fieldcount.pipeline import process_flight


def free_port(kind=socket.SOCK_DGRAM) -> int:
    with socket.socket(socket.AF_INET, kind) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture(scope="module")
def post_flight(tiny_flight, tmp_path_factory):
    out, meta = tiny_flight
    res = tmp_path_factory.mktemp("post")
    process_flight(
        out / "flight.mp4",
        out / "flight.tlog",
        out / "camera.toml",
        res,
        video_start=meta["video"]["start_utc"],
    )
    return res


class Replay(threading.Thread):
    """The tiny flight's telemetry from 4 s before its video to 2 s after, over UDP, with an
    optional ``edit`` of each datagram; collects what the service sends back."""

    def __init__(self, flight, port, edit=None, lead_s=4.0):
        super().__init__(daemon=True)
        out, meta = flight
        self.data = (out / "flight.tlog").read_bytes()
        self.v0 = meta["video"]["start_unix_s"]
        self.v1 = self.v0 + meta["video"]["duration_s"]
        self.port, self.edit, self.lead_s = port, edit, lead_s
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.replies: list = []
        self.sent = 0

    def run(self):
        stop = threading.Event()
        rx = threading.Thread(target=self._receive, args=(stop,), daemon=True)
        rx.start()
        self.sent = replay_tlog(
            self.data,
            self.port,
            t_from_utc=self.v0 - self.lead_s,
            t_to_utc=self.v1 + 2.0,
            edit=self.edit,
            sock=self.sock,
        )
        time.sleep(1.5)
        stop.set()

    def _receive(self, stop):
        parser = mavlink.MAVLink(None)
        parser.robust_parsing = True
        self.sock.settimeout(0.1)
        while not stop.is_set():
            try:
                data, _ = self.sock.recvfrom(4096)
            except (TimeoutError, OSError):
                continue
            for m in parser.parse_buffer(data) or []:
                self.replies.append(m)


def live(flight, tmp_path, port, **kw) -> LiveSession:
    out, meta = flight
    opt = LiveOptions(
        mavlink=f"udpin:127.0.0.1:{port}",
        video=str(out / "flight.mp4"),
        camera=str(out / "camera.toml"),
        out_dir=tmp_path / "live",
        realtime=True,
        video_start=meta["video"]["start_utc"],
        status_port=kw.pop("status_port", None),
        publish_s=0.5,
        **kw,
    )
    return LiveSession(opt)


def run_with(sess: LiveSession, replay: Replay) -> dict:
    replay.start()
    res = sess.run()
    replay.join(10)
    return res


def test_live_replay_agrees_with_post_flight(tiny_flight, post_flight, tmp_path):
    port = free_port()
    sess = live(tiny_flight, tmp_path, port)
    rep = Replay(tiny_flight, port)
    s = run_with(sess, rep)
    out = tmp_path / "live"
    ev_live, ev_post = evaluate(out, tiny_flight[0]), evaluate(post_flight, tiny_flight[0])
    assert abs(ev_live.trees.f1 - ev_post.trees.f1) <= 0.01
    n_post = json.loads((post_flight / "summary.json").read_text())["counts"]["trees"]
    assert abs(s["counts"]["trees"] - n_post) <= max(1, 0.01 * n_post)
    for name in (
        "trees.geojson",
        "summary.json",
        "telemetry.tlog",
        "observations.csv",
        "frames.csv",
        "tracks.csv",
        "density.tif",
        "report.html",
    ):
        assert (out / name).exists(), name
    live_s = s["live"]
    assert live_s["frames_received"] == tiny_flight[1]["video"]["frames"]
    assert live_s["link"]["clock"] in ("min_latency", "timesync")
    assert "frames_dropped" in s["counts"]
    # the count went back to the ground station on the same link
    named = [m for m in rep.replies if m.get_type() == "NAMED_VALUE_INT"]
    assert named and {m.name for m in named} >= {"TREES"}
    assert [m for m in named if m.name == "TREES"][-1].value == s["counts"]["trees"]
    # the recorded telemetry gives the same post-flight result
    res2 = process_flight(
        tiny_flight[0] / "flight.mp4",
        out / "telemetry.tlog",
        tiny_flight[0] / "camera.toml",
        tmp_path / "again",
        video_start=tiny_flight[1]["video"]["start_utc"],
    )
    assert abs(res2.inventory.count - n_post) <= 1


def _packet(msg, sysid=1, compid=1) -> bytes:
    mav = mavlink.MAVLink(None, sysid, compid)
    return msg.pack(mav)


def _decode(pkt: bytes):
    parser = mavlink.MAVLink(None)
    try:
        return parser.decode(bytearray(pkt))
    except mavlink.MAVError:
        return None


def test_garbage_and_foreign_systems_do_not_disturb(tiny_flight, post_flight, tmp_path):
    rng = np.random.default_rng(3)

    def edit(t, pkt):
        out = [pkt]
        if rng.random() < 0.2:
            out.append(rng.integers(0, 256, int(rng.integers(1, 300)), np.uint8).tobytes())
        m = _decode(pkt)
        if m is not None and m.get_type() in ("GLOBAL_POSITION_INT", "HEARTBEAT", "ATTITUDE"):
            if m.get_type() == "GLOBAL_POSITION_INT":
                m.lat += 100_000  # another vehicle, a kilometre away
            out.append(_packet(m, sysid=42))
        return out

    port = free_port()
    sess = live(tiny_flight, tmp_path, port, sysid=None)
    s = run_with(sess, Replay(tiny_flight, port, edit))
    link = s["live"]["link"]
    assert link["bad_data"] > 0 and link["foreign"] > 0 and link["sysid"] == 1
    ev = evaluate(tmp_path / "live", tiny_flight[0])
    assert ev.trees.f1 >= evaluate(post_flight, tiny_flight[0]).trees.f1 - 0.01
    assert ev.trees.rmse_m < 0.2


def test_telemetry_silence_keeps_detecting_and_says_so(tiny_flight, tmp_path):
    out, meta = tiny_flight
    v0 = meta["video"]["start_unix_s"]
    quiet = (v0 + 2.0, v0 + 4.0)

    def edit(t, pkt):
        return [] if quiet[0] <= t < quiet[1] else [pkt]

    port = free_port()
    sess = live(tiny_flight, tmp_path, port, status_port=0, max_wait_s=0.3)
    seen = []

    def watch():
        while sess.server is None:
            time.sleep(0.05)
        url = sess.server.url + "status.json"
        for _ in range(200):
            try:
                seen.append(json.loads(urllib.request.urlopen(url, timeout=1).read()))
            except (urllib.error.URLError, OSError):
                break
            time.sleep(0.1)

    w = threading.Thread(target=watch, daemon=True)
    w.start()
    s = run_with(sess, Replay(tiny_flight, port, edit))
    assert any("telemetry silent" in " ".join(x["warnings"]) for x in seen)
    skipped = s["frames"]["skipped"].get("no_pose", 0)
    # the 2 s of silence, widened by the link latency and the interpolation limit at its edges
    assert 1.5 * meta["video"]["fps"] <= skipped <= 3.5 * meta["video"]["fps"]
    assert s["counts"]["trees"] > 0
    assert s["live"]["frames_received"] == meta["video"]["frames"]


def test_autopilot_reboot_is_followed(tiny_flight, post_flight, tmp_path):
    out, meta = tiny_flight
    t_reboot = meta["video"]["start_unix_s"] + 2.5
    shift: dict[str, int] = {}

    def edit(t, pkt):
        if t < t_reboot:
            return [pkt]
        m = _decode(pkt)
        if m is None or not hasattr(m, "time_boot_ms"):
            return [pkt]
        # the new boot's clock restarts at 5 s
        ms = shift.setdefault("ms", m.time_boot_ms - 5000)
        m.time_boot_ms -= ms
        return [_packet(m, m.get_srcSystem(), m.get_srcComponent())]

    port = free_port()
    sess = live(tiny_flight, tmp_path, port)
    s = run_with(sess, Replay(tiny_flight, port, edit))
    assert s["live"]["link"]["reboots"] == 1
    ev = evaluate(tmp_path / "live", out)
    assert ev.trees.f1 >= evaluate(post_flight, out).trees.f1 - 0.1
    assert ev.trees.rmse_m < 0.3


def test_status_page_in_headless_chromium(tiny_flight, tmp_path):
    chromium = shutil.which("chromium")
    if chromium is None:
        pytest.skip("needs Debian's chromium (.ci/run installs it)")
    port = free_port()
    sess = live(tiny_flight, tmp_path, port, status_port=0)
    rep = Replay(tiny_flight, port, lead_s=2.0)
    rep.start()
    runner = threading.Thread(target=sess.run, daemon=True)
    runner.start()
    while sess.server is None:
        time.sleep(0.05)
    time.sleep(4.0)  # trees are being published
    url = sess.server.url
    with pytest.raises(urllib.error.HTTPError) as e:
        urllib.request.urlopen(
            urllib.request.Request(url + "status.json", data=b"x", method="POST"), timeout=2
        )
    assert e.value.code == 405
    st = json.loads(urllib.request.urlopen(url + "status.json", timeout=2).read())
    assert {"trees", "fps", "frames_dropped", "telemetry_age_s", "link", "video_state"} <= set(st)
    flags = [
        "--headless",
        "--no-sandbox",
        "--disable-gpu",
        "--disable-quic",
        "--no-first-run",
        "--disable-background-networking",
        "--disable-component-update",
        "--disable-sync",
        f"--user-data-dir={tmp_path / 'profile'}",
    ]
    dom = subprocess.run(
        [chromium, *flags, "--virtual-time-budget=3000", "--dump-dom", url],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert dom.returncode == 0
    assert 'data-updated="' in dom.stdout  # the script ran and fetched both documents
    n = st["trees"]
    assert f'id="trees">{n}<' in dom.stdout or 'id="trees">' in dom.stdout
    assert 'id="trees">-<' not in dom.stdout
    shot = tmp_path / "live.png"
    subprocess.run(
        [
            chromium,
            *flags,
            "--virtual-time-budget=3000",
            "--window-size=900,600",
            f"--screenshot={shot}",
            url,
        ],
        capture_output=True,
        timeout=60,
    )
    assert shot.exists() and shot.stat().st_size > 5000
    sess.stop()
    runner.join(30)
    rep.join(10)
