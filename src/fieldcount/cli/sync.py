"""``fieldcount sync``: the video's start on the vehicle clock, before processing."""

from __future__ import annotations

import warnings

import click


def sync_options(f):
    """The sync options shared by every command that puts a video on the telemetry clock."""
    f = click.option(
        "--sync",
        "sync_method",
        type=click.Choice(["event", "auto"]),
        default=None,
        help="Take the start from the first camera event, or estimate it from the "
        "image motion (with --video-start/--time-offset as a guess: +-30 s).",
    )(f)
    f = click.option(
        "--time-offset",
        "time_offset_s",
        type=float,
        default=None,
        help="Video start = first log time + SECONDS.",
    )(f)
    f = click.option(
        "--video-start",
        default=None,
        help="UTC time of the first frame on the vehicle clock, ISO 8601.",
    )(f)
    return f


@click.command("sync")
@click.option("--video", required=True, type=click.Path(dir_okay=False))
@click.option("--telemetry", required=True, type=click.Path(dir_okay=False))
@click.option("--camera", "camera_path", required=True, help="Camera profile TOML or shipped name.")
@click.option("--sysid", type=click.IntRange(1, 255), default=None)
@sync_options
def sync_cmd(video, telemetry, camera_path, sysid, video_start, time_offset_s, sync_method):
    """Put a video on the telemetry's clock and print the UTC of its first frame."""
    from ..config import load_camera
    from ..geo import Camera
    from ..telemetry import read_log
    from ..telemetry.sync import resolve_sync
    from ..video import probe_video

    info = probe_video(video)
    cam = Camera.from_config(load_camera(camera_path))
    if (cam.width, cam.height) != (info.width, info.height):
        cam = cam.scaled(info.width, info.height)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        traj = read_log(telemetry, sysid=sysid)
    for w in caught:
        click.echo(f"warning: {w.message}", err=True)
    res = resolve_sync(
        traj, video, cam, video_start=video_start, time_offset_s=time_offset_s, method=sync_method
    )
    click.echo(res.describe())
