"""``fieldcount simulate SCENARIO --out DIR``."""

from __future__ import annotations

from pathlib import Path

import click

from ._progress import frame_progress


def scenario_argument(scenario: str | None, scenario_file: str | None) -> Path:
    """The scenario file from SCENARIO (shipped name or path) or --scenario-file (exactly one)."""
    from ..sim import scenario_path

    if (scenario is None) == (scenario_file is None):
        raise click.UsageError("give exactly one of SCENARIO and --scenario-file")
    if scenario_file is not None:
        return Path(scenario_file)
    assert scenario is not None
    return scenario_path(scenario)


@click.command("simulate")
@click.argument("scenario", required=False)
@click.option(
    "--scenario-file",
    type=click.Path(dir_okay=False),
    default=None,
    help="A scenario TOML file, whatever its name (instead of SCENARIO).",
)
@click.option(
    "--out",
    "out_dir",
    required=True,
    type=click.Path(file_okay=False),
    help="Folder for the video, the .tlog and the truth.",
)
@click.option("--seed", type=int, default=None, help="Override the scenario's seed.")
@click.option("--quiet", is_flag=True, help="No progress bar.")
def simulate_cmd(
    scenario: str | None, scenario_file: str | None, out_dir: str, seed: int | None, quiet: bool
) -> None:
    """Render a synthetic orchard flight (video, MAVLink .tlog, ground truth).

    SCENARIO is the name of a shipped one (calm, windy, dense, young, demo, grass, overcast,
    high, hillside, domes) or a TOML file (a path with a suffix or a folder, e.g.
    ./mine.toml); --scenario-file takes any path.
    """
    from ..sim import load_scenario, simulate

    path = scenario_argument(scenario, scenario_file)
    sc = load_scenario(path)
    if seed is not None:
        sc = sc.replace(seed=seed)
    with frame_progress(f"simulate {sc.name}", quiet) as progress:
        meta = simulate(sc, out_dir, progress=progress, base_dir=path.parent)
    t = meta["truth"]
    v = meta["video"]
    click.echo(
        f"{sc.name}: {t['trees']} trees ({t['trees_fully_seen']} fully seen), "
        f"{t['gaps']} gaps; "
        f"{v['frames']} frames {v['width']}x{v['height']} at {v['fps']:g} fps, "
        f"video start {v['start_utc']} -> {out_dir}"
    )
