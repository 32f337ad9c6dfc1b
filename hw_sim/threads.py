"""The thread guard every device simulator shares: a failing source ends the device loudly, not silently."""

from __future__ import annotations

import threading

from hw_sim.errors import SimError


class GuardedThreadMixin:
    """Run `self._run()` in the simulator's thread, keep what ended it, re-raise it on `stop`.

    A simulator has a ``self._stop`` threading.Event, starts its loop with
    ``self._start_thread(name)`` and ends it with ``self._join_thread()``.
    """

    _thread = None

    error: BaseException | None = None
    """What ended the simulator thread, if it failed (re-raised by `stop`)."""

    def _run(self) -> None:  # pragma: no cover - every simulator defines its loop
        raise NotImplementedError

    def _guarded_run(self) -> None:
        try:
            self._run()
        except Exception as exc:  # a failing source must not end the device silently
            self.error = exc

    def _start_thread(self, name: str) -> None:
        self._thread = threading.Thread(target=self._guarded_run, name=name, daemon=True)
        self._thread.start()

    def _join_thread(self) -> None:
        """Stop the loop, wait for it, and re-raise what ended it if it failed."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=5.0)
            self._thread = None
        self._raise_error()

    def _raise_error(self) -> None:
        if self.error is not None:
            exc, self.error = self.error, None
            raise SimError(f"{type(self).__name__}: the simulator thread failed: {exc!r}") from exc
