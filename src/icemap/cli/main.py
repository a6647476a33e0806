"""Entry point of the ``icemap`` command: a click group whose subcommands load lazily.

Every :class:`~icemap.errors.IcemapError` becomes one line on stderr and exit status 2; with
``-v`` the traceback is shown too.
"""

from __future__ import annotations

import importlib
import logging
import sys

import click

from icemap import __version__
from icemap.errors import IcemapError

# name -> "module:function"; a module is imported only when its command runs or --help lists it.
COMMANDS = {
    "analyze": "icemap.cli.analyze:analyze",
    "analyze-frame": "icemap.cli.analyze_frame:analyze_frame",
    "config": "icemap.cli.config_cmd:config",
    "evaluate": "icemap.cli.evaluate:evaluate",
    "demo": "icemap.cli.demo:demo",
    "live": "icemap.cli.live:live",
    "report": "icemap.cli.report:report",
    "simulate": "icemap.cli.simulate:simulate",
    "warm-up": "icemap.cli.warm_up:warm_up",
}


class LazyGroup(click.Group):
    def list_commands(self, ctx):
        return sorted(COMMANDS)

    def get_command(self, ctx, name):
        target = COMMANDS.get(name)
        if target is None:
            return None
        module, _, attr = target.partition(":")
        return getattr(importlib.import_module(module), attr)

    def invoke(self, ctx):
        try:
            return super().invoke(ctx)
        except IcemapError as exc:
            from icemap.cli.options import error_message

            if ctx.obj and ctx.obj.get("verbose", 0) > 0:
                logging.getLogger("icemap").exception("failed")
            click.echo(f"icemap: error: {error_message(exc)}", err=True)
            sys.exit(2)


@click.group(cls=LazyGroup, context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(__version__, prog_name="icemap")
@click.pass_context
def cli(ctx):
    """Texture, colour and anomaly mapping for under-ice video.

    Start with `icemap demo` (simulates, analyses and evaluates a short mission), or
    `icemap analyze VIDEO -o OUT` on your own dive.
    """
    ctx.ensure_object(dict)


def main():  # pragma: no cover - console entry point
    cli()
