"""Progress bars of the commands (rich, on stderr): the analysis and the simulator's rendering.

The library reports progress through callbacks (:class:`icemap.pipeline.run.Progress`, the
simulator's ``progress(done, total)``); these classes draw them. ``quiet`` draws nothing.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator
from contextlib import contextmanager

__all__ = ["BarProgress", "console", "render_bar"]


def console():
    """The console bars and summaries go to: stderr, so that stdout stays for results."""
    from rich.console import Console

    return Console(stderr=True)


class BarProgress:
    """The analysis bar: frames done / total, frames per second, time left."""

    def __init__(self, quiet: bool):
        self.quiet = quiet
        self.bar = None

    def start(self, total_frames: int, done_frames: int) -> None:
        if self.quiet:
            return
        from rich.progress import (BarColumn, MofNCompleteColumn, Progress, TaskProgressColumn,
                                   TextColumn, TimeElapsedColumn, TimeRemainingColumn)

        class FpsColumn(TextColumn):
            def render(self, task):
                speed = task.finished_speed or task.speed
                return super().render(task) if speed is None else \
                    TextColumn(f"{speed:5.1f} frames/s").render(task)

        self.bar = Progress(TextColumn("analysing"), BarColumn(), MofNCompleteColumn(),
                            TaskProgressColumn(), FpsColumn("  ... frames/s"),
                            TimeElapsedColumn(), TextColumn("elapsed,"),
                            TimeRemainingColumn(), TextColumn("left"),
                            transient=False, console=console())
        self.bar.start()
        self.task = self.bar.add_task("frames", total=total_frames, completed=done_frames)
        # rich measures speed from advances only, so resumed frames do not inflate it.

    def stage(self, text: str) -> None:
        """A step before the frames, e.g. the background model's fit: one line on stderr."""
        if not self.quiet:
            console().print(text, highlight=False)

    def advance(self, frames: int) -> None:
        if self.bar is not None:
            self.bar.advance(self.task, frames)

    def stop(self) -> None:
        if self.bar is not None:
            self.bar.stop()
            self.bar = None


@contextmanager
def render_bar(total: int, *, quiet: bool, label: str = "rendering"
               ) -> Iterator[Callable[[int, int], None] | None]:
    """A transient bar for the simulator; yields its ``progress(done, total)`` callback, or
    ``None`` when ``quiet``."""
    if quiet:
        yield None
        return
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TimeRemainingColumn

    with Progress(label, BarColumn(), MofNCompleteColumn(), TimeRemainingColumn(),
                  transient=True, console=console()) as bar:
        task = bar.add_task(label, total=total)
        yield lambda done, total: bar.update(task, completed=done)
