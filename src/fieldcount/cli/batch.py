"""``fieldcount batch``: many flights, long flights in segments, on a Dask cluster."""

from __future__ import annotations

import click


@click.command("batch")
@click.argument("manifest", type=click.Path(dir_okay=False))
@click.option("--out", "out_dir", required=True, type=click.Path(file_okay=False))
@click.option("--scheduler", default=None, help="tcp://HOST:8786 of a running Dask scheduler.")
@click.option(
    "--workers",
    type=click.IntRange(1, 1024),
    default=None,
    help="Local cluster size (default: one worker per core).",
)
@click.option("--preset", default=None, help="Pipeline preset TOML for every flight.")
@click.option("--segment-s", type=click.FloatRange(1.0, 1e6), default=60.0, show_default=True)
@click.option("--overlap-s", type=click.FloatRange(0.0, 600.0), default=4.0, show_default=True)
@click.option("--retries", type=click.IntRange(0, 20), default=2, show_default=True)
@click.option(
    "--connect-timeout",
    "connect_timeout_s",
    type=click.FloatRange(0.1, 3600.0),
    default=10.0,
    show_default=True,
    help="Seconds to wait for --scheduler.",
)
@click.option("--quiet", is_flag=True)
def batch_cmd(
    manifest,
    out_dir,
    scheduler,
    workers,
    preset,
    segment_s,
    overlap_s,
    retries,
    connect_timeout_s,
    quiet,
):
    """Process every flight of MANIFEST (TOML or CSV) into OUT: per flight, per field and
    survey (merged), and the change between surveys of a field."""
    from ..config import load_settings
    from ..scale.batch import run_batch

    res = run_batch(
        manifest,
        out_dir,
        scheduler=scheduler,
        workers=workers,
        settings=load_settings(preset) if preset else None,
        segment_s=segment_s,
        overlap_s=overlap_s,
        retries=retries,
        connect_timeout_s=connect_timeout_s,
        progress=None if quiet else lambda m: click.echo(m, err=True),
    )
    s = res.summary
    failed = s["failed"]
    done = len(s["flights"]) - len(failed)
    click.echo(
        f"{done} of {len(s['flights'])} flights done, {s['frames']} frames in "
        f"{s['wall_s']:.1f} s ({s['fps'] or 0:.1f} fps) on {s['workers']} workers -> {out_dir}"
    )
    for name in failed:
        click.echo(f"fieldcount: error: flight {name}: {s['flights'][name].get('error')}", err=True)
    if failed:
        raise SystemExit(1)
