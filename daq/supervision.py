"""Thread supervision: a thread of the daemon's process that dies is reported once, and remembered.

`threading.excepthook` sees every exception that ends a thread (SystemExit included, which the default
hook silently ignores). While a `ThreadWatch` is installed each such death is handed to its `report`
(the daemon: a line on stderr and a `thread.died` entry on /events) and kept in `deaths`, so that the
command can exit non-zero at the end. Several watches (several daemons in one test process) chain.
"""

from __future__ import annotations

import threading
import traceback
from collections.abc import Callable
from typing import Any

_watches: list[ThreadWatch] = []
_previous_hook: Callable[[Any], Any] | None = None
_lock = threading.Lock()


def _hook(args: Any) -> None:
    thread = args.thread
    name = thread.name if thread is not None else "?"
    text = "".join(traceback.format_exception_only(args.exc_type, args.exc_value)).strip()
    for watch in list(_watches):
        watch.died(name, text or args.exc_type.__name__)
    if not _watches and _previous_hook is not None:
        _previous_hook(args)


class ThreadWatch:
    """Collects the deaths of threads while installed; `report(thread_name, error)` is called for each."""

    def __init__(self, report: Callable[[str, str], None]) -> None:
        self.report = report
        self.deaths: list[dict[str, str]] = []
        self._lock = threading.Lock()

    def died(self, thread: str, error: str) -> None:
        with self._lock:
            self.deaths.append({"thread": thread, "error": error})
        try:
            self.report(thread, error)
        except Exception:  # noqa: BLE001 - reporting must not hide the death itself
            pass

    def install(self) -> None:
        global _previous_hook
        with _lock:
            if self in _watches:
                return
            if not _watches:
                _previous_hook = threading.excepthook
                threading.excepthook = _hook
            _watches.append(self)

    def uninstall(self) -> None:
        global _previous_hook
        with _lock:
            if self not in _watches:
                return
            _watches.remove(self)
            if not _watches and _previous_hook is not None:
                threading.excepthook = _previous_hook
                _previous_hook = None
