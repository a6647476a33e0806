"""``icemap config``: print every parameter with its default, as TOML to start a --config from."""

from __future__ import annotations

import click


@click.command("config")
@click.option("--markdown", is_flag=True, help="Print the table of docs/configuration.md instead.")
@click.option("--outputs-markdown", is_flag=True,
              help="Print the method and column tables of docs/outputs.md instead.")
def config(markdown, outputs_markdown):
    """Print the default configuration (TOML, with the source of every default).

    Example: icemap config > mission.toml, edit it, then icemap analyze ... --config mission.toml
    """
    from icemap.config import defaults_markdown, defaults_toml

    if outputs_markdown:
        from icemap.methods import methods_markdown
        from icemap.schema import TABLES, table_markdown

        text = "\n".join([methods_markdown()] + [table_markdown(t) for t in TABLES])
    else:
        text = defaults_markdown() if markdown else defaults_toml()
    click.echo(text, nl=False)
