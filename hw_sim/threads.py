"""The thread guard every device simulator shares: a failing source ends the device loudly, not silently."""

from __future__ import annotations

from hw_sim.errors import SimError


class GuardedThreadMixin:
    """Run `self._run()` in the simulator's thread, keep what ended it, re-raise it on `stop`.

    A simulator starts its thread with ``target=self._guarded_run`` and calls
    ``self._raise_error()`` when it stops.
    """

    error: BaseException | None = None
    """What ended the simulator thread, if it failed (re-raised by `stop`)."""

    def _run(self) -> None:  # pragma: no cover - every simulator defines its loop
        raise NotImplementedError

    def _guarded_run(self) -> None:
        try:
            self._run()
        except Exception as exc:  # a failing source must not end the device silently
            self.error = exc

    def _raise_error(self) -> None:
        if self.error is not None:
            exc, self.error = self.error, None
            raise SimError(f"{type(self).__name__}: the simulator thread failed: {exc!r}") from exc
