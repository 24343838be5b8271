"""``fieldcount live``: trees geotagged in flight from MAVLink and a camera stream."""

from __future__ import annotations

import click

from ._settings import dem_option, detector_options, run_settings


@click.command("live")
@click.option(
    "--mavlink",
    required=True,
    help="pymavlink connection: udpin:0.0.0.0:14550, udpout:HOST:PORT, tcp:HOST:PORT, "
    "/dev/ttyUSB0,57600 ...",
)
@click.option(
    "--video",
    "video",
    required=True,
    help="Camera device number, RTSP/UDP/HTTP stream URL, or a file (with --realtime).",
)
@click.option("--camera", "camera_path", required=True, help="Camera profile TOML or name.")
@click.option("--out", "out_dir", required=True, type=click.Path(file_okay=False))
@detector_options
@dem_option
@click.option("--realtime", is_flag=True, help="Play a file at its own frame rate.")
@click.option(
    "--video-start",
    default=None,
    help="For a file: UTC (vehicle clock) of its first frame; plays it in step with the telemetry.",
)
@click.option(
    "--video-latency-s",
    type=click.FloatRange(0.0, 10.0),
    default=0.0,
    show_default=True,
    help="Camera-to-computer delay of a live stream.",
)
@click.option(
    "--sysid",
    type=click.IntRange(1, 255),
    default=None,
    help="The vehicle's MAVLink system id (default: the first autopilot heard).",
)
@click.option("--status-host", default="127.0.0.1", show_default=True)
@click.option("--status-port", type=click.IntRange(0, 65535), default=8765, show_default=True)
@click.option("--no-status", is_flag=True, help="No status server.")
@click.option("--publish-s", type=click.FloatRange(0.2, 600.0), default=2.0, show_default=True)
@click.option(
    "--max-wait-s",
    type=click.FloatRange(0.0, 30.0),
    default=1.0,
    show_default=True,
    help="How long a frame waits for the telemetry after it.",
)
@click.option(
    "--duration-s", type=click.FloatRange(0.0, None), default=None, help="Stop after this long."
)
@click.option("--quiet", is_flag=True)
def live_cmd(
    mavlink,
    video,
    camera_path,
    out_dir,
    preset,
    detector,
    dem_path,
    realtime,
    video_start,
    video_latency_s,
    sysid,
    status_host,
    status_port,
    no_status,
    publish_s,
    max_wait_s,
    duration_s,
    quiet,
):
    """Count trees while flying: telemetry and video in, trees.geojson and summary.json
    rewritten as they grow, the count sent back over MAVLink, a status page on loopback; the
    full post-flight outputs at the end (end of stream, Ctrl-C or SIGTERM)."""
    from ..live import LiveOptions, run_live

    opt = LiveOptions(
        mavlink=mavlink,
        video=video,
        camera=camera_path,
        out_dir=out_dir,
        settings=run_settings(preset, detector, dem_path),
        realtime=realtime,
        video_start=video_start,
        video_latency_s=video_latency_s,
        sysid=sysid,
        status_host=status_host,
        status_port=None if no_status else status_port,
        publish_s=publish_s,
        max_wait_s=max_wait_s,
        duration_s=duration_s,
    )
    from ..live.status import LOOPBACK_NAMES

    if not no_status and status_host not in LOOPBACK_NAMES:
        click.echo(
            f"fieldcount: warning: --status-host {status_host}: the status page listens beyond "
            "this computer; anyone on that network can read the flight's status and trees",
            err=True,
        )
    s = run_live(opt, None if quiet else lambda m: click.echo(m, err=True))
    click.echo(f"{s.get('counts', {}).get('trees', 0)} trees -> {out_dir}")
