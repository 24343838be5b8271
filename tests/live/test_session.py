"""Live mode: a simulated flight's telemetry and video replayed on a manual clock (one thread,
no waiting: the faults), and on loopback in real time (UDP, pymavlink's own replay program,
the status page, a network stream lost and back)."""

import copy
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
from builders import chromium_flags, replay_tlog
from clocked import clocked_session
from ports import free_port, free_ports
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from fieldcount.evaluate import evaluate
from fieldcount.live import LiveOptions, LiveSession
from fieldcount.pipeline import process_flight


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


def test_live_replay_agrees_with_post_flight(tiny_flight, tiny_results, tmp_path):
    out = tmp_path / "live"
    sess, link, _ = clocked_session(tiny_flight, out)
    s = sess.run()
    assert sess.state == "done"
    ev_live, ev_post = evaluate(out, tiny_flight[0]), evaluate(tiny_results, tiny_flight[0])
    assert abs(ev_live.trees.f1 - ev_post.trees.f1) <= 0.01
    n_post = json.loads((tiny_results / "summary.json").read_text())["counts"]["trees"]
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
    # the count goes back to the ground station on the same link
    named = [m[1:] for m in link.outbox() if m[0] == "named_int"]
    assert named and {name for name, _ in named} >= {"TREES"}
    assert [v for name, v in named if name == "TREES"][-1] == s["counts"]["trees"]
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


def test_garbage_and_foreign_systems_do_not_disturb(tiny_flight, tiny_results, tmp_path):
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

    sess, _, _ = clocked_session(tiny_flight, tmp_path / "live", edit=edit, sysid=None)
    s = sess.run()
    link = s["live"]["link"]
    assert link["bad_data"] > 0 and link["foreign"] > 0 and link["sysid"] == 1
    ev = evaluate(tmp_path / "live", tiny_flight[0])
    post = evaluate(tiny_results, tiny_flight[0]).trees  # the same flight, post-flight
    assert ev.trees.f1 >= post.f1 - 0.01
    # the garbage moves no tree: as close as the post-flight run's (on this 14-tree flight
    # 0.18 m with the whole view's ground under the crowns, 0.21 m with the ground beside them)
    assert ev.trees.rmse_m <= post.rmse_m + 0.02 and ev.trees.rmse_m < 0.25


def test_telemetry_silence_keeps_detecting_and_says_so(tiny_flight, tmp_path):
    out, meta = tiny_flight
    v0 = meta["video"]["start_unix_s"]
    # 3 s: clearly past the status page's 2 s threshold (a 2 s gap only grazed it)
    quiet = (v0 + 1.5, v0 + 4.5)

    def edit(t, pkt):
        return [] if quiet[0] <= t < quiet[1] else [pkt]

    sess, _, clock = clocked_session(tiny_flight, tmp_path / "live", edit=edit, max_wait_s=0.3)
    seen = []
    last = [0.0]

    def watch(now):  # the status page's view, ten times a second
        if sess.state == "running" and now - last[0] >= 0.1:
            seen.append(sess.status().as_dict())
            last[0] = now

    clock.on_advance(watch)
    s = sess.run()
    assert any("telemetry silent" in " ".join(x["warnings"]) for x in seen)
    skipped = s["frames"]["skipped"].get("no_pose", 0)
    # the 3 s of silence, widened by the link latency and the interpolation limit at its edges
    assert 2.5 * meta["video"]["fps"] <= skipped <= 4.5 * meta["video"]["fps"]
    assert s["counts"]["trees"] > 0
    assert s["live"]["frames_received"] == meta["video"]["frames"]


def test_autopilot_reboot_is_followed(tiny_flight, tiny_results, tmp_path):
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

    sess, _, _ = clocked_session(tiny_flight, tmp_path / "live", edit=edit)
    s = sess.run()
    assert s["live"]["link"]["reboots"] == 1
    ev = evaluate(tmp_path / "live", out)
    assert ev.trees.f1 >= evaluate(tiny_results, out).trees.f1 - 0.1
    assert ev.trees.rmse_m < 0.3


def test_a_second_vehicle_with_our_system_id_is_not_a_reboot(tiny_flight, tiny_results, tmp_path):
    """Another vehicle's packets under our system id (its own boot clock, another airframe
    type) are counted as foreign; ours keep their geotags."""
    out, meta = tiny_flight

    def edit(t, pkt):
        m = _decode(pkt)
        if m is None:
            return [pkt]
        if m.get_type() == "HEARTBEAT":
            twin = copy.copy(m)
            twin.type = 1 if m.type != 1 else 2  # a fixed wing beside our copter
            return [pkt, _packet(twin, m.get_srcSystem(), m.get_srcComponent())]
        if not hasattr(m, "time_boot_ms") or m.time_boot_ms < 40000:
            return [pkt]
        twin = copy.copy(m)
        twin.time_boot_ms -= 30000  # booted 30 s after ours
        return [pkt, _packet(twin, m.get_srcSystem(), m.get_srcComponent())]

    sess, _, _ = clocked_session(tiny_flight, tmp_path / "live", edit=edit)
    s = sess.run()
    link = s["live"]["link"]
    assert link["reboots"] == 0 and link["foreign"] > 0
    ev = evaluate(tmp_path / "live", out)
    assert ev.trees.f1 >= evaluate(tiny_results, out).trees.f1 - 0.1


def test_status_page_in_headless_chromium(tiny_flight, tmp_path):
    """The status page of a session held mid-flight (its manual clock stops 4 s into the video
    while Chromium reads the page), served by the real status server on loopback."""
    chromium = shutil.which("chromium")
    if chromium is None:
        pytest.skip("needs Debian's chromium (.ci/run installs it)")
    sess, _, clock = clocked_session(tiny_flight, tmp_path / "live", status_port=0)
    hold_at = tiny_flight[1]["video"]["start_unix_s"] + 4.0  # trees are being published
    held, release = threading.Event(), threading.Event()

    def hold(now):
        if now >= hold_at and not release.is_set():
            held.set()
            release.wait(120)

    clock.on_advance(hold)
    runner = threading.Thread(target=sess.run, daemon=True)
    runner.start()
    try:
        assert held.wait(60)
        url = sess.server.url
        with pytest.raises(urllib.error.HTTPError) as e:
            urllib.request.urlopen(
                urllib.request.Request(url + "status.json", data=b"x", method="POST"), timeout=2
            )
        assert e.value.code == 405
        st = json.loads(urllib.request.urlopen(url + "status.json", timeout=2).read())
        keys = {"trees", "fps", "frames_dropped", "telemetry_age_s", "link", "video_state"}
        assert keys <= set(st)
        assert st["trees"] > 0
        flags = chromium_flags(tmp_path)
        dom = subprocess.run(
            [chromium, *flags, "--virtual-time-budget=3000", "--dump-dom", url],
            capture_output=True,
            text=True,
            timeout=60,
        )
        assert dom.returncode == 0
        assert 'data-updated="' in dom.stdout  # the script ran and fetched both documents
        assert f'id="trees">{st["trees"]}<' in dom.stdout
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
    finally:
        release.set()
        sess.stop()
        runner.join(60)


def _mavplayback(tlog, port, tmp_path):
    """pymavlink's own Tk replay program on a virtual screen, sending to ``port``."""
    import os
    import sys

    xvfb = shutil.which("Xvfb")
    script = shutil.which("mavplayback.py") or str(
        __import__("pathlib").Path(sys.executable).parent / "mavplayback.py"
    )
    if xvfb is None or not __import__("pathlib").Path(script).exists():
        pytest.skip("needs Debian's xvfb and pymavlink's mavplayback.py (.ci/run installs them)")
    display = f":{free_port(socket.SOCK_STREAM) % 400 + 100}"
    x = subprocess.Popen(
        [xvfb, display, "-screen", "0", "800x600x24", "-nolisten", "tcp"],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    time.sleep(1.0)
    env = {**os.environ, "DISPLAY": display}
    p = subprocess.Popen(
        [
            sys.executable,
            script,
            "--out",
            f"127.0.0.1:{port}",
            "--fgout",
            f"127.0.0.1:{free_port()}",
            str(tlog),
        ],
        env=env,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        text=True,
        cwd=tmp_path,
    )
    return x, p


def _replay_with_mavplayback(flight, post, tmp_path, watch_latency=False):
    from builders import read_csv, tlog_between

    out, meta = flight
    v0 = meta["video"]["start_unix_s"]
    v1 = v0 + meta["video"]["duration_s"]
    cut = tmp_path / "replay.tlog"
    cut.write_bytes(tlog_between((out / "flight.tlog").read_bytes(), v0 - 4.0, v1 + 3.0))
    port = free_port()
    sess = live(flight, tmp_path, port)
    seen: dict[tuple[float, float], float] = {}
    stop = threading.Event()

    def watch():  # when each tree first appears in trees.geojson
        path = tmp_path / "live" / "trees.geojson"
        while not stop.is_set():
            try:
                fc = json.loads(path.read_text())
                now = time.time()
                for f in fc["features"]:
                    lon, lat = f["geometry"]["coordinates"]
                    seen.setdefault((lat, lon), now)
            except (OSError, ValueError):
                pass
            time.sleep(0.2)

    w = threading.Thread(target=watch, daemon=True)
    if watch_latency:
        w.start()
    x, p = _mavplayback(cut, port, tmp_path)
    try:
        s = sess.run()
    finally:
        stop.set()
        p.terminate()
        x.terminate()
        p.wait(10)
        x.wait(10)
    res = tmp_path / "live"
    ev_live, ev_post = evaluate(res, out), evaluate(post, out)
    n_post = json.loads((post / "summary.json").read_text())["counts"]["trees"]
    assert abs(ev_live.trees.f1 - ev_post.trees.f1) <= 0.01
    assert abs(s["counts"]["trees"] - n_post) <= max(1, 0.01 * n_post)
    assert s["live"]["link"]["packets"] > 100
    if not watch_latency:
        return s, None
    # latency: from the frame a tree left the view in to its first appearance in trees.geojson
    host_of = {int(r["frame"]): float(r["t_host"]) for r in read_csv(res / "frames.csv")}
    # a tree first leaves the frame when its first track ends (later passes see it again)
    track_end: dict[tuple[int, int], int] = {}
    for r in read_csv(res / "tracks.csv"):
        key = (int(r["tree_id"]), int(r["track_id"]))
        track_end[key] = max(track_end.get(key, -1), int(r["frame"]))
    last: dict[int, int] = {}
    for (tree, _), f in track_end.items():
        last[tree] = min(last.get(tree, f), f)
    trees = read_csv(res / "trees.csv")
    from fieldcount.geo.frames import LocalFrame

    fr = LocalFrame(float(trees[0]["lat"]), float(trees[0]["lon"]), 0.0)
    keys = list(seen)
    kxy = fr.to_enu(np.array([k[0] for k in keys]), np.array([k[1] for k in keys]))[:, :2]
    lat_s = []
    for t in trees:
        xy = fr.to_enu(float(t["lat"]), float(t["lon"]))[..., :2].reshape(2)
        d = np.linalg.norm(kxy - xy, axis=1)
        first = min((seen[keys[i]] for i in np.nonzero(d < 1.0)[0]), default=None)
        if first is not None and int(t["id"]) in last:
            lat_s.append(first - host_of[last[int(t["id"])]])
    return s, np.array(lat_s)


def test_mavplayback_replay_agrees_with_post_flight(tiny_flight, tiny_results, tmp_path):
    _replay_with_mavplayback(tiny_flight, tiny_results, tmp_path)


@pytest.mark.slow
def test_demo_flight_live_through_mavplayback(demo_flight, demo_results, tmp_path):
    s, latency = _replay_with_mavplayback(demo_flight, demo_results[0], tmp_path, True)
    assert len(latency) >= 0.9 * s["counts"]["trees"]
    assert latency.max() <= 3.0
    print(
        f"latency after leaving the frame: median {np.median(latency):.2f} s, "
        f"max {latency.max():.2f} s; dropped {s['counts']['frames_dropped']}"
    )


def test_video_stream_lost_and_back(tiny_flight, tmp_path):
    """A UDP MPEG-TS stream (as many drone links send) stops for a while, then comes back."""
    ffmpeg = shutil.which("ffmpeg")
    if ffmpeg is None:
        pytest.skip("needs Debian's ffmpeg (.ci/run installs it)")
    out, meta = tiny_flight
    vport, port = free_ports(2)

    def stream():
        return subprocess.Popen(
            [
                ffmpeg,
                "-v",
                "error",
                "-readrate",  # twice the clip's own pace: the reader has no clock to keep
                "2",
                "-i",
                str(out / "flight.mp4"),
                "-c:v",
                "mpeg4",
                "-q:v",
                "3",
                "-f",
                "mpegts",
                f"udp://127.0.0.1:{vport}?pkt_size=1316",
            ],
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
        )

    opt = LiveOptions(
        mavlink=f"udpin:127.0.0.1:{port}",
        video=f"udp://127.0.0.1:{vport}",
        camera=str(out / "camera.toml"),
        out_dir=tmp_path / "live",
        status_port=None,
        publish_s=0.5,
        duration_s=40.0,
    )
    sess = LiveSession(opt)
    sess.frames.read_timeout_s = 1.5
    sess.frames.open_timeout_s = 20.0
    rep = Replay(tiny_flight, port, lead_s=2.0)
    runner = threading.Thread(target=sess.run, daemon=True)
    runner.start()
    rep.start()
    first = stream()
    first.wait(30)  # the whole clip once
    states = []
    for _ in range(40):  # the stream is silent: the reader notices and reopens
        states.append(sess.frames.state)
        if sess.frames.losses:
            break
        time.sleep(0.1)
    n_first = sess.frames.received
    second = stream()
    second.wait(30)
    time.sleep(2.0)
    sess.stop()
    runner.join(30)
    rep.join(10)
    assert n_first > 0.5 * meta["video"]["frames"]
    assert sess.frames.losses >= 1
    assert sess.frames.received > n_first + 0.5 * meta["video"]["frames"]  # it came back
    summary = json.loads((tmp_path / "live" / "summary.json").read_text())
    assert summary["live"]["video_losses"] >= 1
    assert (tmp_path / "live" / "frames.csv").exists()


def test_a_missing_video_file_is_one_line(tiny_flight, tmp_path):
    from click.testing import CliRunner

    from fieldcount.cli import cli

    r = CliRunner().invoke(
        cli,
        [
            "live",
            "--mavlink",
            f"udpin:127.0.0.1:{free_port()}",
            "--video",
            str(tmp_path / "nope.mp4"),
            "--camera",
            str(tiny_flight[0] / "camera.toml"),
            "--out",
            str(tmp_path / "o"),
            "--no-status",
        ],
    )
    assert r.exit_code == 1 and "nope.mp4: no such file" in r.output
    assert len(r.output.strip().splitlines()) == 1
