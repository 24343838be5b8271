"""``fieldcount simulate SCENARIO --out DIR``."""

from __future__ import annotations

import click

from ._progress import frame_progress


@click.command("simulate")
@click.argument("scenario")
@click.option(
    "--out",
    "out_dir",
    required=True,
    type=click.Path(file_okay=False),
    help="Folder for the video, the .tlog and the truth.",
)
@click.option("--seed", type=int, default=None, help="Override the scenario's seed.")
@click.option("--quiet", is_flag=True, help="No progress bar.")
def simulate_cmd(scenario: str, out_dir: str, seed: int | None, quiet: bool) -> None:
    """Render a synthetic orchard flight (video, MAVLink .tlog, ground truth).

    SCENARIO is a scenario TOML file or the name of a shipped one (calm, windy, dense, young,
    demo).
    """
    from ..sim import load_scenario, scenario_path, simulate

    path = scenario_path(scenario)
    sc = load_scenario(path)
    if seed is not None:
        sc = sc.replace(seed=seed)
    with frame_progress(f"simulate {sc.name}", quiet) as progress:
        meta = simulate(sc, out_dir, progress=progress, base_dir=path.parent)
    if not quiet:
        t = meta["truth"]
        v = meta["video"]
        click.echo(
            f"{sc.name}: {t['trees']} trees ({t['trees_fully_seen']} fully seen), "
            f"{t['gaps']} gaps; "
            f"{v['frames']} frames {v['width']}x{v['height']} at {v['fps']:g} fps, "
            f"video start {v['start_utc']} -> {out_dir}"
        )
