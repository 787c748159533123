"""A tqdm bar over the tasks of a batch: done, failed and in-flight counts."""

from __future__ import annotations

import sys

__all__ = ["BatchProgress"]


class BatchProgress:
    """Counts of a running batch, shown as a tqdm bar on stderr when `enabled`."""

    def __init__(self, total: int | None, enabled: bool, description: str = "tasks"):
        # in flight: sent to the backend and not back (running, or queued on a worker)
        self.done = self.failed = self.in_flight = 0
        self._bar = None
        if enabled:
            from tqdm.auto import tqdm

            self._bar = tqdm(
                total=total, desc=description, unit="task", file=sys.stderr, dynamic_ncols=True
            )

    def started(self) -> None:
        self.in_flight += 1
        self._show(0)

    def finished(self, ok: bool, *, was_running: bool = True) -> None:
        if was_running:
            self.in_flight -= 1
        if ok:
            self.done += 1
        else:
            self.failed += 1
        self._show(1)

    def unusable(self) -> None:
        """A task counted done whose result could not be used after all: count it failed."""
        self.done -= 1
        self.failed += 1
        self._show(0)

    def _show(self, advance: int) -> None:
        if self._bar is None:
            return
        self._bar.set_postfix(
            done=self.done, failed=self.failed, in_flight=self.in_flight, refresh=False
        )
        self._bar.update(advance)

    def close(self) -> None:
        if self._bar is not None:
            self._bar.close()
