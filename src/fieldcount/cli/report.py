"""``fieldcount report``: the analytics and the report again from a finished run."""

from __future__ import annotations

import dataclasses

import click


@click.command("report")
@click.argument("results", type=click.Path(file_okay=False))
@click.option("--preset", default=None, help="Pipeline preset TOML (its [survey], [zones]).")
@click.option("--zones", "zones_path", default=None, help="Zone rule table TOML ([zones]).")
@click.option(
    "--cell-m",
    type=click.FloatRange(0.5, 10000.0),
    default=None,
    help="Density cell size in metres.",
)
@click.option("--small-max-m", type=click.FloatRange(0.05, 50.0), default=None)
@click.option("--young-max-m", type=click.FloatRange(0.05, 50.0), default=None)
@click.option("--no-html", is_flag=True, help="Only the GIS outputs, no report.html.")
def report_cmd(results, preset, zones_path, cell_m, small_max_m, young_max_m, no_html):
    """Rebuild the planting grid, missing trees, density grids, zones and report.html of RESULTS
    (a `fieldcount process` output folder) without reprocessing the video."""
    from ..config import SurveyConfig, load_settings, load_zones
    from ..export.results import build_report

    st = load_settings(preset)
    changes = {
        k: v
        for k, v in (
            ("density_cell_m", cell_m),
            ("small_max_m", small_max_m),
            ("young_max_m", young_max_m),
        )
        if v is not None
    }
    if changes:
        from ..errors import ConfigError

        try:
            survey = dataclasses.replace(st.survey, **changes)
        except ConfigError as exc:
            raise click.BadParameter(str(exc)) from None
        assert isinstance(survey, SurveyConfig)
        st = dataclasses.replace(st, survey=survey)
    if zones_path:
        st = dataclasses.replace(st, zones=load_zones(zones_path))
    a = build_report(results, st, html=False if no_html else None)
    g = a["planting_grid"]
    grid = (
        f"{g['rows']} rows, {g['row_spacing_m']:.2f} m x {g['tree_spacing_m']:.2f} m"
        if g["found"]
        else f"no planting grid ({g['reason']})"
    )
    click.echo(
        f"{a['density']['trees_in_cells']} trees, {a['missing_trees']} missing; {grid}; "
        f"{len(a['zones'])} zones -> {results}"
    )
