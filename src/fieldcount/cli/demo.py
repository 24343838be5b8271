"""``fieldcount demo``: the main job on the embedded default flight.

Simulates the shipped ``demo`` scenario into ``OUT/flight`` (unless an identical simulation is
already there), processes it like a real flight into ``OUT/results`` (``fieldcount process``
with the simulated video start), scores the result against the truth and prints the count and
the score.
"""

from __future__ import annotations

import json
from pathlib import Path

import click

from ._progress import frame_progress


def _is_current(out: Path, scenario_toml: str) -> bool:
    needed = (
        "flight.mp4",
        "flight.tlog",
        "truth.csv",
        "frames_truth.csv",
        "scenario.json",
        "scenario.toml",
    )
    if not all((out / n).exists() for n in needed):
        return False
    return (out / "scenario.toml").read_text() == scenario_toml


@click.command("demo")
@click.option(
    "--out",
    "out_dir",
    default="demo",
    show_default=True,
    type=click.Path(file_okay=False),
    help="Folder for the demo flight and its results.",
)
@click.option(
    "--scenario", default=None, help="Shipped scenario to run instead of demo (or a TOML path)."
)
@click.option(
    "--scenario-file",
    type=click.Path(dir_okay=False),
    default=None,
    help="A scenario TOML file to run instead of demo, whatever its name.",
)
@click.option("--quiet", is_flag=True, help="No progress bars (the result lines stay).")
def demo_cmd(out_dir: str, scenario: str | None, scenario_file: str | None, quiet: bool) -> None:
    """Simulate the demo flight if it is not there, process it, print the count and score."""
    # simulate -> process -> evaluate
    from ..sim import load_scenario, simulate
    from .simulate import scenario_argument

    if scenario is None and scenario_file is None:
        scenario = "demo"
    path = scenario_argument(scenario, scenario_file)
    sc = load_scenario(path)
    out = Path(out_dir)
    flight_dir = out / "flight"
    if _is_current(flight_dir, sc.to_toml()):
        click.echo(f"demo flight already simulated in {flight_dir}")
        meta = json.loads((flight_dir / "scenario.json").read_text())
    else:
        with frame_progress(f"simulate {sc.name}", quiet) as progress:
            meta = simulate(sc, flight_dir, progress=progress, base_dir=path.parent)
    t, v, tl = meta["truth"], meta["video"], meta["telemetry"]
    click.echo(
        f"simulated '{sc.name}': {t['trees']} trees ({t['trees_fully_seen']} fully seen), "
        f"{t['gaps']} missing, classes {t['size_classes']}; {v['frames']} frames "
        f"{v['width']}x{v['height']} @ {v['fps']:g} fps from {v['start_utc']}; "
        f"tlog link latency median {tl['link_latency_s']['median']:.2f} s, "
        f"max {tl['link_latency_s']['max']:.2f} s"
    )
    from ..evaluate import evaluate
    from ..pipeline import process_flight

    results = out / "results"
    with frame_progress("process", quiet) as progress:
        res = process_flight(
            flight_dir / "flight.mp4",
            flight_dir / "flight.tlog",
            flight_dir / "camera.toml",
            results,
            video_start=meta["video"]["start_utc"],
            progress=progress,
            overwrite=True,  # the demo's own results folder: each run replaces the last
        )
    ev = evaluate(results, flight_dir)
    c = res.summary["counts"]
    classes = ", ".join(f"{k} {v}" for k, v in c["size_classes"].items())
    frames = res.summary["frames"]["processed"]
    click.echo(
        f"counted {c['trees']} trees ({classes}) in {frames} frames at "
        f"{res.summary['timings']['fps']:.1f} fps -> {results}"
    )
    click.echo(ev.table())
