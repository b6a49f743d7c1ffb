"""The one progress bar every long command shows (rich; quiet when stderr is not a terminal)."""

from __future__ import annotations

from typing import Any

__all__ = ["progress_bar", "progress_callback"]


def progress_bar(enabled: bool, *, transient: bool = False, unit: str = "renders") -> Any:
    """A ``rich.progress.Progress`` on stderr with a bar, counts, rate (``unit``/s) and ETA.

    Disabled (draws nothing) unless ``enabled`` and stderr is a terminal, so
    logs and CI output stay clean.
    """
    from rich.console import Console
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, ProgressColumn, TextColumn, TimeRemainingColumn
    from rich.text import Text

    class _Rate(ProgressColumn):
        def render(self, task: Any) -> Text:
            speed = task.finished_speed or task.speed
            return Text(f"{speed:.1f} {unit}/s" if speed else "", style="progress.data.speed")

    console = Console(stderr=True)
    return Progress(
        TextColumn("[progress.description]{task.description}"),
        BarColumn(),
        MofNCompleteColumn(),
        _Rate(),
        TimeRemainingColumn(),
        console=console,
        disable=not (enabled and console.is_terminal),
        transient=transient,
    )


def progress_callback(progress: Any, total: int, description: str):
    """A ``(advance, close)`` pair for the shared progress bar (renders/s, ETA) on stderr, or no-ops."""
    if callable(progress):
        return progress, lambda: None
    if not progress:
        return None, lambda: None
    bar = progress_bar(True, transient=True)
    bar.start()
    task = bar.add_task(description, total=total)
    return (lambda k: bar.advance(task, k)), bar.stop
