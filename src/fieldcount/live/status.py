"""The live service's read-only status server: JSON and a small live map page.

``GET /status.json``: counts, frames per second, dropped frames, telemetry age, link and video
state, the current footprint. ``GET /trees.geojson``: the trees written so far. ``GET /``: a
page that polls both every second and draws the trees, the footprint and the counts (no
external scripts or tiles: it works in the field without internet). Anything else than GET is
refused (405). Bound to 127.0.0.1 unless told otherwise.
"""

from __future__ import annotations

import dataclasses
import json
import threading
from collections.abc import Callable
from dataclasses import dataclass
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from pathlib import Path

from ..errors import ServiceError

__all__ = ["PAGE", "LinkStatus", "LiveStatus", "StatusServer"]

# how often the server looks for a stop: the end of a run waits at most this long for it
SHUTDOWN_POLL_S = 0.05


@dataclass(frozen=True)
class LinkStatus:
    """The MAVLink link as the status page shows it."""

    url: str
    sysid: int | None
    packets: int
    bad_data: int
    foreign: int
    reboots: int
    sent: int
    clock: str
    host_minus_vehicle_s: float | None


@dataclass(frozen=True)
class LiveStatus:
    """A live run now: counts, frames, the video and the link, where the camera looks, and
    the warnings a pilot must see (``status.json``, and ``summary.json``'s ``live``)."""

    trees: int
    missing: int | None
    fps: float
    frames_received: int
    frames_processed: int
    frames_dropped: int
    frames_skipped: dict[str, int]
    video_state: str
    video_losses: int
    telemetry_age_s: float | None
    link: LinkStatus
    footprint_lonlat: list[list[float]]
    position_lonlat: list[float] | None
    warnings: list[str]
    uptime_s: float

    def as_dict(self) -> dict:
        """The JSON form (the keys of ``status.json``)."""
        return dataclasses.asdict(self)


PAGE = """<!DOCTYPE html>
<html lang="en"><head><meta charset="utf-8"><title>fieldcount live</title>
<meta name="viewport" content="width=device-width, initial-scale=1">
<style>
body{font-family:system-ui,sans-serif;margin:0;background:#10161c;color:#e8eef3}
header{display:flex;gap:1.5em;padding:.6em 1em;background:#1b252e;flex-wrap:wrap}
.v{font-size:1.6em;font-weight:600}.l{font-size:.75em;color:#9fb3c8}
#warn{display:none;background:#b3261e;padding:.4em 1em}
canvas{display:block;width:100vw;height:calc(100vh - 5em)}
</style></head><body>
<header>
<div><div class="v" id="trees">-</div><div class="l">trees</div></div>
<div><div class="v" id="missing">-</div><div class="l">missing</div></div>
<div><div class="v" id="fps">-</div><div class="l">frames/s</div></div>
<div><div class="v" id="dropped">-</div><div class="l">dropped frames</div></div>
<div><div class="v" id="telemetry">-</div><div class="l">telemetry</div></div>
<div><div class="v" id="video">-</div><div class="l">video</div></div>
</header>
<div id="warn"></div>
<canvas id="map"></canvas>
<script>
"use strict";
let trees = [], footprint = [], track = [];
function project(pts, w, h) {
  const all = pts.concat(footprint);
  if (!all.length) return null;
  let x0 = Infinity, x1 = -Infinity, y0 = Infinity, y1 = -Infinity;
  for (const [x, y] of all) { x0 = Math.min(x0, x); x1 = Math.max(x1, x);
    y0 = Math.min(y0, y); y1 = Math.max(y1, y); }
  const k = Math.cos((y0 + y1) / 2 * Math.PI / 180);
  const s = 0.9 * Math.min(w / Math.max((x1 - x0) * k, 1e-7), h / Math.max(y1 - y0, 1e-7));
  return ([x, y]) => [w / 2 + (x - (x0 + x1) / 2) * k * s, h / 2 - (y - (y0 + y1) / 2) * s];
}
function draw() {
  const c = document.getElementById("map"), g = c.getContext("2d");
  c.width = c.clientWidth; c.height = c.clientHeight;
  g.fillStyle = "#10161c"; g.fillRect(0, 0, c.width, c.height);
  const p = project(trees.concat(track), c.width, c.height);
  if (!p) return;
  if (track.length > 1) { g.strokeStyle = "#5c7cfa"; g.beginPath();
    track.forEach((q, i) => { const [x, y] = p(q); i ? g.lineTo(x, y) : g.moveTo(x, y); });
    g.stroke(); }
  g.fillStyle = "#7fd35a";
  for (const q of trees) { const [x, y] = p(q); g.beginPath(); g.arc(x, y, 3, 0, 7); g.fill(); }
  if (footprint.length > 2) { g.strokeStyle = "#f2c14e"; g.lineWidth = 2; g.beginPath();
    footprint.forEach((q, i) => { const [x, y] = p(q); i ? g.lineTo(x, y) : g.moveTo(x, y); });
    g.closePath(); g.stroke(); }
}
async function poll() {
  try {
    const s = await (await fetch("status.json", {cache: "no-store"})).json();
    const set = (id, v) => { document.getElementById(id).textContent = v; };
    set("trees", s.trees); set("missing", s.missing === null ? "-" : s.missing);
    set("fps", s.fps.toFixed(1)); set("dropped", s.frames_dropped);
    set("telemetry", s.telemetry_age_s === null ? "none" : s.telemetry_age_s.toFixed(1) + " s");
    set("video", s.video_state);
    const w = document.getElementById("warn");
    w.style.display = s.warnings.length ? "block" : "none";
    w.textContent = s.warnings.join(" \\u2022 ");
    footprint = s.footprint_lonlat || [];
    if (s.position_lonlat) {
      track.push(s.position_lonlat); if (track.length > 2000) track.shift();
    }
    const fc = await (await fetch("trees.geojson", {cache: "no-store"})).json();
    trees = fc.features.map(f => f.geometry.coordinates);
    document.body.dataset.updated = String(Date.now());
  } catch (e) { /* the service is restarting or the file is being replaced: next time */ }
  draw();
}
poll(); setInterval(poll, 1000); window.addEventListener("resize", draw);
</script></body></html>
"""


# Host headers always served: a page on another site that resolves its own name to 127.0.0.1
# (DNS rebinding) sends its own name, and is refused
LOOPBACK_NAMES = ("localhost", "127.0.0.1", "[::1]", "::1")


class StatusServer:
    """Serve ``status()`` (a dict) and ``out_dir/trees.geojson`` on ``host:port`` (0: any).

    Only GET is served (every other method: 405); a request whose Host header is neither a
    loopback name nor ``host`` itself (nor one of ``extra_hosts``, for a server bound to every
    address) gets 403. ``exposed`` is True when it listens beyond loopback."""

    def __init__(
        self,
        status: Callable[[], dict],
        out_dir: str | Path,
        host: str = "127.0.0.1",
        port: int = 8765,
        extra_hosts: tuple[str, ...] = (),
    ):
        out = Path(out_dir)

        class Handler(BaseHTTPRequestHandler):
            def _send(self, code: int, body: bytes, ctype: str) -> None:
                self.send_response(code)
                self.send_header("Content-Type", ctype)
                self.send_header("Content-Length", str(len(body)))
                self.send_header("Cache-Control", "no-store")
                self.end_headers()
                self.wfile.write(body)

            def do_GET(self) -> None:  # noqa: N802 (http.server's name)
                path = self.path.split("?", 1)[0]
                if path in ("/", "/index.html"):
                    self._send(200, PAGE.encode(), "text/html; charset=utf-8")
                elif path == "/status.json":
                    body = json.dumps(status(), default=str).encode()
                    self._send(200, body, "application/json")
                elif path == "/trees.geojson":
                    f = out / "trees.geojson"
                    body = (
                        f.read_bytes()
                        if f.exists()
                        else b'{"type":"FeatureCollection","features":[]}'
                    )
                    self._send(200, body, "application/geo+json")
                else:
                    self._send(404, b"not found\n", "text/plain")

            def _refuse(self) -> None:
                self.send_response(405)
                self.send_header("Allow", "GET")
                self.send_header("Content-Type", "text/plain")
                self.send_header("Content-Length", "10")
                self.end_headers()
                if self.command != "HEAD":
                    self.wfile.write(b"read-only\n")

            def __getattr__(self, name: str):
                # every method but GET (HEAD, OPTIONS, POST, any other): 405, not 501
                if name.startswith("do_"):
                    return self._refuse
                raise AttributeError(name)

            def parse_request(self) -> bool:
                if not super().parse_request():
                    return False
                host = (self.headers.get("Host") or "").strip().lower()
                name = (
                    host.rsplit(":", 1)[0] if not host.startswith("[") else host.split("]")[0] + "]"
                )
                if name not in allowed:  # a DNS-rebinding page names its own host
                    self._send(403, b"host not allowed\n", "text/plain")
                    return False
                return True

            def log_message(
                self, format: str, *args: object
            ) -> None:  # quiet: the service has its own output
                pass

        allowed = set(LOOPBACK_NAMES) | {h.lower() for h in extra_hosts}
        if host not in ("", "0.0.0.0", "::"):
            allowed.add(host.lower() if ":" not in host else f"[{host.lower()}]")
        self.exposed = host not in LOOPBACK_NAMES
        try:
            self.httpd = ThreadingHTTPServer((host, port), Handler)
        except OSError as exc:
            raise ServiceError(
                f"--status-port {port}: cannot serve the status page on {host}:{port} "
                f"({exc.strerror}); give another port, or 0 for any free one"
            ) from None
        self.httpd.daemon_threads = True
        self.address = self.httpd.server_address[:2]
        self.thread = threading.Thread(
            target=self.httpd.serve_forever,
            kwargs={"poll_interval": SHUTDOWN_POLL_S},
            name="fieldcount-status",
            daemon=True,
        )

    @property
    def url(self) -> str:
        host, port = self.address[0], self.address[1]
        host = host.decode() if isinstance(host, bytes) else host
        return f"http://{host}:{port}/"

    def start(self) -> StatusServer:
        """Serve in a thread; returns the server."""
        self.thread.start()
        return self

    def stop(self) -> None:
        """Stop serving and close the port."""
        self.httpd.shutdown()
        self.httpd.server_close()
