"""The progress bar of long renders (rich, on stderr); a null context when off."""

from __future__ import annotations

import contextlib


def progress_bar(enabled: bool):
    """A ``rich.progress.Progress`` to add tasks to, or ``nullcontext(None)``."""
    if not enabled:
        return contextlib.nullcontext(None)
    from rich.console import Console
    from rich.progress import (
        BarColumn,
        Progress,
        TextColumn,
        TimeElapsedColumn,
        TimeRemainingColumn,
    )

    return Progress(
        TextColumn("{task.description}"),
        BarColumn(),
        TextColumn("{task.percentage:>5.1f}%"),
        TimeElapsedColumn(),
        TimeRemainingColumn(),
        console=Console(stderr=True),
        transient=False,
    )
