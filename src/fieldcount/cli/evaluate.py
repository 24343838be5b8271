"""``fieldcount evaluate RESULTS --truth DIR``."""

from __future__ import annotations

from pathlib import Path

import click


@click.command("evaluate")
@click.argument("results", type=click.Path(file_okay=False))
@click.option(
    "--truth",
    "truth_dir",
    required=True,
    type=click.Path(file_okay=False),
    help="A simulated flight's folder (truth.csv, frames_truth.csv, scenario.json).",
)
@click.option(
    "--radius",
    "radius_m",
    type=click.FloatRange(min=0.01, max=50.0),
    default=None,
    help="Matching radius in metres (default: min(1 m, 0.4 x tree spacing)).",
)
@click.option(
    "--json",
    "json_path",
    type=click.Path(dir_okay=False),
    default=None,
    help="Also write the scores as JSON here (default RESULTS/evaluation.json).",
)
@click.option("--quiet", is_flag=True, help="No table on stdout.")
def evaluate_cmd(
    results: str, truth_dir: str, radius_m: float | None, json_path: str | None, quiet: bool
) -> None:
    """Score a result folder against the truth: detection, geolocation, size, tracking."""
    from ..evaluate import evaluate
    from ..outputs import write_json_atomic

    ev = evaluate(results, truth_dir, radius_m=radius_m)
    out = Path(json_path) if json_path else Path(results) / "evaluation.json"
    write_json_atomic(out, ev.to_dict(), indent=2, default=float)
    if not quiet:
        click.echo(ev.table())
