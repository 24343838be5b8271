"""``fieldcount info LOG``."""

from __future__ import annotations

import json
import warnings

import click


@click.command("info")
@click.argument("log", type=click.Path(dir_okay=False))
@click.option(
    "--sysid",
    type=click.IntRange(1, 255),
    default=None,
    help="The vehicle's MAVLink system id (default: the autopilot with most data).",
)
@click.option("--json", "as_json", is_flag=True, help="Print JSON instead of text.")
def info_cmd(log: str, sysid: int | None, as_json: bool) -> None:
    """What a pilot checks in a flight log (.tlog, .bin, .ulg) before processing it."""
    from ..telemetry.info import log_info

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # they are listed in the report itself
        li = log_info(log, sysid=sysid)
    if as_json:
        click.echo(json.dumps(li.to_dict(), indent=2))
        return
    h = li.home
    lines = [
        f"{li.path}: {li.kind} log" + (f", vehicle system {li.sysid}" if li.sysid else ""),
        f"  time      {li.start_utc} to {li.end_utc} ({li.duration_s:.1f} s)",
        f"  clock     {li.clock_method}"
        + (f", {li.boot_segments} boot segments" if li.boot_segments > 1 else "")
        + (
            f", link latency median {li.link_latency_median_s:.2f} s"
            if li.link_latency_median_s is not None
            else ""
        ),
        f"  home      {h['lat']:.7f}, {h['lon']:.7f}, {h['alt_amsl_m']:.1f} m AMSL",
        f"  height    {li.height_range_m[0]:.1f} to {li.height_range_m[1]:.1f} m above home",
        "  rates     " + ", ".join(f"{k} {v:.1f} Hz" for k, v in li.rates_hz.items()),
        "  GNSS      "
        + ", ".join(f"{k}: {v}" for k, v in li.gnss_fix.items())
        + (f"; h_acc median {li.h_acc_median_m:.2f} m" if li.h_acc_median_m is not None else "")
        + (f"; {li.satellites_median:.0f} satellites" if li.satellites_median is not None else ""),
        f"  camera    {li.camera_events} event(s); gimbal attitude {'yes' if li.gimbal else 'no'}",
        "  messages  " + ", ".join(f"{k} {v}" for k, v in sorted(li.messages.items())),
        f"  ready for geotagging: {'yes' if li.ready_for_geotagging else 'NO'}",
    ]
    lines += [f"  problem: {p}" for p in li.problems]
    lines += [f"  warning: {w}" for w in li.warnings]
    click.echo("\n".join(lines))
