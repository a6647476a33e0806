"""Options shared by several subcommands, each defined once (as rasterio's ``rio/options.py``),
and helpers to turn them into library arguments.

Defaults come from the library's dataclasses (:class:`~icemap.pipeline.options.AnalyzeOptions`,
the config sections), so a default is written in one place. The library's messages name its
parameters; :data:`PARAMETER_FLAGS` maps those to the flags a command-line user typed.
"""

from __future__ import annotations

import logging
from dataclasses import fields
from pathlib import Path

import click

from icemap.pipeline.options import AnalyzeOptions

# Library parameter -> the command-line flag that sets it. The library's messages name a
# parameter in backticks ("`stride` must be >= 1"); the error handler shows the flag instead.
PARAMETER_FLAGS = {
    "stride": "--stride",
    "start_s": "--start",
    "end_s": "--end",
    "nav": "--nav",
    "nav_topic": "--nav-topic",
    "out": "-o",
    "resume": "--resume",
    "overwrite": "--overwrite",
}


def option_default(name: str):
    """The default of ``AnalyzeOptions.<name>``."""
    f = next(f for f in fields(AnalyzeOptions) if f.name == name)
    return f.default_factory() if callable(f.default_factory) else f.default


def verbosity_options(func=None, *, quiet: bool = True):
    """``-v`` (repeatable) adds logging and tracebacks; ``-q`` silences progress output.

    ``quiet=False`` leaves ``-q`` out, for commands without a bar or summary.
    """
    if func is None:
        return lambda f: verbosity_options(f, quiet=quiet)
    if quiet:
        func = click.option("-q", "--quiet", is_flag=True,
                            help="No progress bar or summary.")(func)
    func = click.option("-v", "--verbose", count=True,
                        help="Log what happens (-vv for debug); show tracebacks on errors.")(func)
    return func


def plural(n: int, word: str, words: str | None = None) -> str:
    """``"1 frame"``, ``"2 frames"`` (``words``: an irregular plural)."""
    return f"{n} {word if n == 1 else words or word + 's'}"


def config_option(func):
    """``--config FILE``: a TOML file of parameters."""
    return click.option("--config", "config_path", type=click.Path(path_type=Path),
                        help="TOML file of parameters (docs/configuration.md).")(func)


def mask_option(func):
    """``--mask PNG``: the pixels to analyse."""
    return click.option(
        "--mask", type=click.Path(path_type=Path),
        help="PNG of the frame size: white = analysed, black = ignored (vehicle, tether).")(func)


def workers_option(help: str = "Worker processes."):
    """``--workers N``, by default one per core."""
    return click.option("--workers", type=click.IntRange(min=1),
                        default=lambda: option_default("workers"),
                        show_default="number of cores", help=help)


def truth_option(help: str, *, required: bool = False, exists: bool = False):
    """``--truth PATH``: the ground truth of a simulated or annotated mission."""
    return click.option("--truth", "truth_path", required=required,
                        type=click.Path(path_type=Path, exists=exists), help=help)


def setup_logging(ctx: click.Context, verbose: int, quiet: bool) -> None:
    """Record the verbosity for the error handler and configure the ``icemap`` logger."""
    ctx.ensure_object(dict)
    root = ctx.find_root()
    root.ensure_object(dict)
    root.obj["verbose"] = verbose
    level = logging.WARNING if verbose == 0 else logging.INFO if verbose == 1 else logging.DEBUG
    if quiet:
        level = logging.ERROR
    logging.basicConfig(level=level, format="%(levelname)s %(name)s: %(message)s", force=True)


def parse_size(ctx, param, value: str) -> tuple[int, int]:
    """Click callback: ``WIDTHxHEIGHT`` -> ``(width, height)``."""
    try:
        w, h = (int(v) for v in value.lower().split("x"))
    except ValueError:
        raise click.BadParameter(f"expected WIDTHxHEIGHT such as 1280x720, got {value!r}")
    if w <= 0 or h <= 0:
        raise click.BadParameter(f"width and height must be positive, got {value!r}")
    return w, h


def error_message(exc: Exception) -> str:
    """The message of a library error, with each parameter it names given as its flag.

    >>> from icemap.errors import InputError
    >>> error_message(InputError("`stride` must be >= 1, got 0"))
    '--stride must be >= 1, got 0'
    """
    text = str(exc)
    for param, flag in PARAMETER_FLAGS.items():
        text = text.replace(f"`{param}`", flag)
    return text
