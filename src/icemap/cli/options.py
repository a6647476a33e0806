"""Options shared by several subcommands, and helpers to turn them into library arguments."""

from __future__ import annotations

import logging

import click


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
