"""``fieldcount process``: the post-flight job (DESIGN contract)."""

from __future__ import annotations

import click

from ._progress import frame_progress
from .sync import sync_options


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
@click.option("--preset", default=None, help="Pipeline preset TOML (default: the defaults).")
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
@sync_options
def process_cmd(
    video,
    telemetry,
    camera_path,
    out_dir,
    preset,
    sysid,
    frames,
    stride,
    quiet,
    annotated_video,
    video_start,
    time_offset_s,
    sync_method,
):
    """Count and map the trees of one flight: video + telemetry log -> GIS layers."""
    from ..config import load_settings
    from ..pipeline import process_flight

    start, stop = _frames(frames)
    with frame_progress("process", quiet) as progress:
        res = process_flight(
            video,
            telemetry,
            camera_path,
            out_dir,
            settings=load_settings(preset),
            video_start=video_start,
            time_offset_s=time_offset_s,
            sync=sync_method,
            sysid=sysid,
            start=start,
            stop=stop,
            stride=stride,
            progress=progress,
            annotated_video=annotated_video,
        )
    s = res.summary
    c = s["counts"]
    click.echo(
        f"{c['trees']} trees ({', '.join(f'{k} {v}' for k, v in c['size_classes'].items())}) "
        f"over {s['area_covered_ha']:.2f} ha; {s['frames']['processed']} frames at "
        f"{s['timings']['fps']:.1f} fps; sync {s['sync']['method']} -> {out_dir}"
    )
