"""The ``fieldcount`` command: a thin click layer over the library.

Every FieldcountError becomes one line on stderr and exit status 1, never a traceback.
"""

from __future__ import annotations

import sys

import click

from .._version import __version__
from ..errors import FieldcountError

__all__ = ["main", "cli"]


class _Group(click.Group):
    def invoke(self, ctx: click.Context):
        try:
            return super().invoke(ctx)
        except FieldcountError as exc:
            click.echo(f"fieldcount: error: {exc}", err=True)
            ctx.exit(1)
        except KeyboardInterrupt:
            click.echo("fieldcount: interrupted", err=True)
            ctx.exit(130)


@click.group(cls=_Group, context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(__version__, "--version", prog_name="fieldcount")
def cli() -> None:
    """Count and map orchard trees from UAV video and MAVLink telemetry."""


def _register() -> None:
    from . import batch, demo, detect, evaluate, info, live, process, report, simulate, sync

    cli.add_command(simulate.simulate_cmd)
    cli.add_command(evaluate.evaluate_cmd)
    cli.add_command(demo.demo_cmd)
    cli.add_command(info.info_cmd)
    cli.add_command(sync.sync_cmd)
    cli.add_command(detect.detect_cmd)
    cli.add_command(process.process_cmd)
    cli.add_command(report.report_cmd)
    cli.add_command(batch.batch_cmd)
    cli.add_command(live.live_cmd)


_register()


def main(argv: list[str] | None = None) -> None:
    """The ``fieldcount`` command (``argv``: the arguments, default the process's)."""
    cli.main(args=argv, prog_name="fieldcount", standalone_mode=True)


if __name__ == "__main__":  # pragma: no cover
    main(sys.argv[1:])
