"""``fieldcount process``: the post-flight job (DESIGN contract)."""

from __future__ import annotations

import click

from ._progress import frame_progress
from ._settings import dem_option, detector_options, run_settings
from .sync import sync_options

# the run finished but its result needs a look (with --strict; documented in the user guide)
EXIT_NEEDS_LOOK = 3


def _frames(text: str | None) -> tuple[int, int | None]:
    if not text:
        return 0, None
    a, _, b = text.partition(":")
    try:
        return int(a or 0), (int(b) if b else None)
    except ValueError:
        raise click.BadParameter(f"expected A:B frame numbers, got {text!r}") from None


@click.command("process")
@click.option("--video", required=True, type=click.Path(dir_okay=False))
@click.option("--telemetry", required=True, type=click.Path(dir_okay=False))
@click.option("--camera", "camera_path", required=True, help="Camera profile TOML or shipped name.")
@click.option("--out", "out_dir", required=True, type=click.Path(file_okay=False))
@detector_options
@dem_option
@click.option("--sysid", type=click.IntRange(1, 255), default=None)
@click.option("--frames", "frames", default=None, help="A:B, only frames A to B-1.")
@click.option("--stride", type=click.IntRange(1, 1000), default=1, show_default=True)
@click.option("--quiet", is_flag=True, help="No progress bar (the result line stays).")
@click.option(
    "--annotated-video",
    "annotated_video",
    default=None,
    type=click.Path(dir_okay=False),
    help="Also write the frames with detections, track ids, the count and a map (MP4).",
)
@click.option("--overwrite", is_flag=True, help="Replace the earlier run in --out, whole.")
@click.option(
    "--allow-partial",
    is_flag=True,
    help="Process even when the log gives a pose to fewer than half the frames.",
)
@click.option(
    "--strict",
    is_flag=True,
    help="Exit with status 3 when the run finished but its result needs a look (see summary.json"
    " 'health').",
)
@sync_options
def process_cmd(
    video,
    telemetry,
    camera_path,
    out_dir,
    preset,
    detector,
    dem_path,
    sysid,
    frames,
    stride,
    quiet,
    annotated_video,
    overwrite,
    allow_partial,
    strict,
    video_start,
    time_offset_s,
    sync_method,
):
    """Count and map the trees of one flight: video + telemetry log -> GIS layers."""
    from ..pipeline import process_flight

    start, stop = _frames(frames)
    with frame_progress("process", quiet) as progress:
        res = process_flight(
            video,
            telemetry,
            camera_path,
            out_dir,
            settings=run_settings(preset, detector, dem_path),
            video_start=video_start,
            time_offset_s=time_offset_s,
            sync=sync_method,
            sysid=sysid,
            start=start,
            stop=stop,
            stride=stride,
            progress=progress,
            annotated_video=annotated_video,
            overwrite=overwrite,
            allow_partial=allow_partial,
        )
    s = res.summary
    if res.sync.assumed_utc:
        click.echo("fieldcount: warning: --video-start has no time zone: taken as UTC", err=True)
    c = s["counts"]
    click.echo(
        f"{c['trees']} trees ({', '.join(f'{k} {v}' for k, v in c['size_classes'].items())}) "
        f"over {s['area_covered_ha']:.2f} ha; {s['frames']['processed']} frames at "
        f"{s['timings']['fps']:.1f} fps; sync {s['sync']['method']} -> {out_dir}"
    )
    report_health(s, strict)


def report_health(summary: dict, strict: bool) -> None:
    """Each problem of the run's health verdict as a warning line on stderr; exit status 3
    with ``strict`` when there is one."""
    from ..analysis.health import HEALTH_LOOK

    health = summary.get("health") or {}
    for problem in health.get("problems", []):
        click.echo(f"fieldcount: warning: {problem}", err=True)
    if strict and health.get("verdict") == HEALTH_LOOK:
        raise SystemExit(EXIT_NEEDS_LOOK)
