"""``icemap warm-up``: compile the analysis kernels once, ahead of the first analysis."""

from __future__ import annotations

import click


@click.command("warm-up")
def warm_up():
    """Compile icemap's numba kernels into their cache (about 15 s of one core, once).

    The first `icemap analyze` after installing does this by itself and says so; running it
    ahead (`make install` does) makes that first analysis as fast as the later ones. Nothing
    to do when the kernels are already compiled for this icemap and machine.
    """
    from icemap.pipeline.warmup import cache_dir, is_warm, timed_warm_up

    if is_warm():
        click.echo(f"icemap: the analysis kernels are already compiled ({cache_dir()}); "
                   f"nothing to do", err=True)
        return
    click.echo(f"icemap: compiling the analysis kernels into {cache_dir()} (about 15 s of "
               f"one core, once) ...", err=True)
    _, seconds = timed_warm_up()
    click.echo(f"icemap: compiled in {seconds:.1f} s; analyses now start at full speed",
               err=True)
