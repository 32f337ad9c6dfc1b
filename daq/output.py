"""Writing an output file: never half-written, never clobbered silently.

`atomic_output(path, force=...)` is the one way every command writes its outputs (model files, URDF,
cohort sessions, recovered files, calibration files): the content goes to a temporary file in the same
directory, which is renamed over `path` only once the block completes (os.replace, atomic on POSIX), so
a crash, a full disk or Ctrl-C leaves either the old file or the new one and never half of one. An
existing `path` is refused unless `force`, with a message that names the file and the flag; a missing
directory, a directory in the file's place and an unwritable directory are one-line OutputErrors too.
"""

from __future__ import annotations

import contextlib
import os
import stat
import tempfile
from collections.abc import Iterator
from pathlib import Path
from typing import IO, Any

from daq.errors import OutputError


def check_output(path: str | os.PathLike[str], *, force: bool = False, flag: str = "--force") -> Path:
    """Refuse early (before long work) what `atomic_output` would refuse; returns the path."""
    path = Path(path)
    directory = path.parent if str(path.parent) else Path(".")
    if path.is_dir():
        raise OutputError(f"{path}: is a directory; expected a file path")
    if not directory.is_dir():
        what = "is not a directory" if directory.exists() else "does not exist"
        raise OutputError(f"{path}: its directory {directory} {what}")
    if (path.exists() or path.is_symlink()) and not force:
        raise OutputError(f"{path}: exists; pass {flag} to overwrite it")
    return path


def _umask() -> int:
    """The process's umask, read without changing it (os.umask would, for every thread, for a moment)."""
    with contextlib.suppress(OSError, ValueError):
        with open("/proc/self/status", encoding="ascii") as fh:
            for line in fh:
                if line.startswith("Umask:"):
                    return int(line.split()[1], 8)
    return 0o022


def _mode_for(path: Path) -> int:
    """An overwritten file keeps its mode; a new one gets what open() would give it (mkstemp's is 0600)."""
    try:
        return stat.S_IMODE(os.stat(path).st_mode)
    except OSError:
        return 0o666 & ~_umask()


@contextlib.contextmanager
def atomic_output(
    path: str | os.PathLike[str],
    *,
    force: bool = False,
    text: bool = False,
    flag: str = "--force",
    fsync: bool = True,
) -> Iterator[IO[Any]]:
    """A file handle for the new content of `path`; renamed over `path` when the block ends without error.

    The temporary file (``.NAME.XXXX.tmp`` beside `path`; its `.name` is its path, for writers that want
    one) is removed if the block raises. `text`: a UTF-8 text handle instead of a binary one.
    """
    path = check_output(path, force=force, flag=flag)
    directory = path.parent if str(path.parent) else Path(".")
    try:
        fd, tmp_name = tempfile.mkstemp(dir=directory, prefix=f".{path.name}.", suffix=".tmp")
    except OSError as exc:
        raise OutputError(f"{path}: cannot write in {directory} ({exc.strerror or exc})") from None
    done = False
    try:
        os.fchmod(fd, _mode_for(path))
        os.close(fd)  # reopened by name: the handle's .name is then the temporary file's path
        handle: IO[Any] = open(tmp_name, "w", encoding="utf-8") if text else open(tmp_name, "wb")  # noqa: SIM115
        with handle:
            yield handle
            handle.flush()
            if fsync:
                os.fsync(handle.fileno())
        if not force and (path.exists() or path.is_symlink()):  # appeared meanwhile: still not clobbered
            raise OutputError(f"{path}: exists; pass {flag} to overwrite it")
        os.replace(tmp_name, path)
        done = True
    except OSError as exc:
        raise OutputError(f"{path}: writing failed ({exc.strerror or exc}); {path} is unchanged") from None
    finally:
        if not done:
            with contextlib.suppress(OSError):
                os.unlink(tmp_name)
