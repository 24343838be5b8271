"""``fieldcount detect IMAGE --out DIR``: trees in a still image or an orthomosaic."""

from __future__ import annotations

import click

from ._progress import frame_progress
from ._settings import detector_options, run_settings


@click.command("detect")
@click.argument("image", type=click.Path(dir_okay=False))
@click.option("--out", "out_dir", required=True, type=click.Path(file_okay=False))
@click.option(
    "--gsd",
    "gsd_m",
    type=click.FloatRange(min=1e-4, max=100.0),
    default=None,
    help="Metres per pixel (required for images that are not georeferenced).",
)
@detector_options
@click.option(
    "--tile",
    "tile_px",
    type=click.IntRange(256, 16384),
    default=2048,
    show_default=True,
    help="Tile size for large images, pixels.",
)
@click.option("--no-overlay", is_flag=True, help="Do not write overlay.png.")
@click.option("--quiet", is_flag=True, help="No progress bar (the result line stays).")
def detect_cmd(image, out_dir, gsd_m, preset, detector, tile_px, no_overlay, quiet):
    """Detect tree canopies in IMAGE (GeoTIFF orthomosaic, or any image with --gsd)."""
    from ..detect.ortho import detect_image, overview, write_outputs

    settings = run_settings(preset, detector)
    with frame_progress("detect", quiet, unit="tile") as progress:
        res = detect_image(
            image, settings=settings, gsd_m=gsd_m, tile_px=tile_px, progress=progress
        )
    files = write_outputs(res, out_dir, None if no_overlay else overview(image))
    where = "WGS84" if res.georeferenced else "pixel coordinates"
    click.echo(
        f"{image}: {res.count} trees ({res.width}x{res.height} px at {res.gsd_m:.3f} m/px, "
        f"{where}) -> " + ", ".join(str(f) for f in files)
    )
