"""``fieldcount sync``: the video's start on the vehicle clock, before processing."""

from __future__ import annotations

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
    """Put a video on the telemetry's clock and print the UTC of its first frame and how
    much of the video the log covers (under half: an error naming both time ranges)."""
    from ..analysis.health import FULL_POSE_SHARE
    from ..config import Settings
    from ..pipeline import check_overlap, prepare_flight

    prep = prepare_flight(
        video,
        telemetry,
        camera_path,
        video_start=video_start,
        time_offset_s=time_offset_s,
        sync=sync_method,
        sysid=sysid,
    )
    for w in prep.log_warnings:
        click.echo(f"warning: {w}", err=True)
    click.echo(prep.sync.describe())
    if prep.sync.assumed_utc:
        click.echo("fieldcount: warning: --video-start has no time zone: taken as UTC", err=True)
    ov = check_overlap(prep, Settings())
    click.echo(f"overlap: {ov.describe()}")
    if ov.share < FULL_POSE_SHARE:
        click.echo(f"fieldcount: warning: {ov.likely_cause()}", err=True)
