"""``icemap config``: print every parameter with its default, as TOML to start a --config from."""

from __future__ import annotations

import click


@click.command("config")
@click.option("--markdown", is_flag=True, help="Print the table of docs/configuration.md instead.")
def config(markdown):
    """Print the default configuration (TOML, with the source of every default).

    Example: icemap config > mission.toml, edit it, then icemap analyze ... --config mission.toml
    """
    from icemap.config import defaults_markdown, defaults_toml

    click.echo(defaults_markdown() if markdown else defaults_toml(), nl=False)
