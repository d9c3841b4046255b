"""The progress bar of the long commands (base layer: no stage imports it)."""

from __future__ import annotations


class Progress:
    """A rich progress bar on a terminal, nothing otherwise: `slam run`'s over frames (time
    remaining), `slam batch`'s over runs (`label`, `elapsed`: time elapsed)."""

    def __init__(self, enabled: bool, total: int, label: str = "slam run", elapsed: bool = False) -> None:
        self._p = None
        if enabled:
            from rich.progress import BarColumn, MofNCompleteColumn, Progress as RichProgress, TextColumn, TimeElapsedColumn, TimeRemainingColumn

            self._p = RichProgress(
                TextColumn(f"[bold]{label}"),
                BarColumn(),
                MofNCompleteColumn(),
                TextColumn("{task.fields[info]}"),
                TimeElapsedColumn() if elapsed else TimeRemainingColumn(),
                transient=False,
            )
            self._p.start()
            self._task = self._p.add_task("items", total=total or None, info="")

    def advance(self, info: str) -> None:
        if self._p is not None:
            self._p.update(self._task, advance=1, info=info)

    def close(self) -> None:
        if self._p is not None:
            self._p.stop()
