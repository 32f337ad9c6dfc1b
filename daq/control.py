"""The daemon's control protocol: one JSON object per line over a Unix socket (mode 0600).

Request: ``{"cmd": "<name>", ...parameters}``. Reply: ``{"ok": true, ...}`` or
``{"ok": false, "error": "<one line>"}``. Bad lines (over 64 KiB, not JSON,
not an object, unknown command, wrong parameters, out of order) get an error
reply and change nothing; they never stop acquisition.

Commands (parameters, with types):

=================  ==============================================================
``status``         –
``session.start``  pair: str, persona: str, task: str, subject: {height_m, mass_kg} (optional), notes: str (optional)
``trial.start``    variation: str, repetition: int >= 1
``mark``           task_point: int >= 0
``trial.stop``     –
``bias.capture``   seconds: number > 0 (optional, default 5), variation: str (optional: the current one)
``session.stop``   –
``model.load``     path: str; frames: {q: [[...]], qdot: [[...]]} (optional, task frames of a new variation)
``model.unload``   –
``prediction.enable``  – (re-enables prediction after a safety stop)
``shutdown``       –
=================  ==============================================================
"""

from __future__ import annotations

import contextlib
import errno
import json
import os
import socket
import stat
import threading
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from daq.errors import ControlError

MAX_LINE_BYTES = 64 * 1024
MAX_SOCKET_PATH_BYTES = 107  # sun_path is 108 bytes with its terminating NUL
LISTEN_BACKLOG = 128  # clients waiting to be accepted (fifty `status` calls at once must all get in)
RUNTIME_DIR_VARIABLE = "$XDG_RUNTIME_DIR"
# Text parameters: longest accepted, in characters. A name ends up in the session's file name.
MAX_NAME_CHARS = 64
MAX_TEXT_CHARS = {"notes": 4000, "path": 4096}

# name -> {parameter: (types, required)}
COMMANDS: dict[str, dict[str, tuple[tuple[type, ...], bool]]] = {
    "status": {},
    "session.start": {
        "pair": ((str,), True),
        "persona": ((str,), True),
        "task": ((str,), True),
        "subject": ((dict,), False),
        "notes": ((str,), False),
    },
    "trial.start": {"variation": ((str,), True), "repetition": ((int,), True)},
    "mark": {"task_point": ((int,), True)},
    "trial.stop": {},
    "bias.capture": {"seconds": ((int, float), False), "variation": ((str,), False)},
    "session.stop": {},
    "model.load": {"path": ((str,), True), "frames": ((dict,), False)},
    "model.unload": {},
    "prediction.enable": {},
    "shutdown": {},
}


def resolve_socket_path(path: str | Path) -> Path:
    """A configured socket path with a leading ``$XDG_RUNTIME_DIR`` (and ``~``) expanded.

    ``$XDG_RUNTIME_DIR`` is the user's private runtime directory (mode 0700, /run/user/UID); where the
    variable is unset, a directory of the user's own, /tmp/rhhi-UID, created 0700 by the server (a shared,
    world-writable /tmp would let another local user squat the socket).
    """
    text = str(path)
    if text == RUNTIME_DIR_VARIABLE or text.startswith(RUNTIME_DIR_VARIABLE + "/"):
        runtime = os.environ.get("XDG_RUNTIME_DIR") or f"/tmp/rhhi-{os.getuid()}"
        text = runtime + text[len(RUNTIME_DIR_VARIABLE) :]
    return Path(os.path.expanduser(text))


def _check_text(cmd: str, key: str, value: str) -> None:
    """A text parameter of sane length without control characters (a name goes into a file name)."""
    limit = MAX_TEXT_CHARS.get(key, MAX_NAME_CHARS)
    if len(value) > limit:
        raise ControlError(f"{cmd}: {key}: expected at most {limit} characters, got {len(value)}")
    allowed = "\n\t" if key == "notes" else ""
    bad = next((ch for ch in value if not ch.isprintable() and ch not in allowed), None)
    if bad is not None:
        raise ControlError(f"{cmd}: {key}: expected printable text, got the control character {bad!r}")
    if key != "notes" and key != "path" and not value.strip():
        raise ControlError(f"{cmd}: {key}: expected a non-empty name")


def parse_request(line: bytes) -> dict[str, Any]:
    """Decode and check one request line; raises ControlError with a one-line reason."""
    if len(line) > MAX_LINE_BYTES:
        raise ControlError(f"request: line of {len(line)} bytes exceeds the {MAX_LINE_BYTES}-byte limit")
    try:
        text = line.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise ControlError(f"request: not UTF-8 text (byte {exc.start})") from None
    try:
        request = json.loads(text)
    except (json.JSONDecodeError, RecursionError) as exc:
        reason = exc.msg if isinstance(exc, json.JSONDecodeError) else "nested too deeply"
        raise ControlError(f"request: invalid JSON ({reason})") from None
    if not isinstance(request, dict):
        raise ControlError(f"request: expected a JSON object, got {type(request).__name__}")
    cmd = request.get("cmd")
    if not isinstance(cmd, str):
        raise ControlError('request: "cmd": expected a command name string')
    spec = COMMANDS.get(cmd)
    if spec is None:
        raise ControlError(f'request: "cmd": unknown command {cmd!r}; expected one of {", ".join(COMMANDS)}')
    for key in request:
        if key != "cmd" and key not in spec:
            allowed = ", ".join(spec) or "none"
            raise ControlError(f"{cmd}: unknown parameter {key!r}; expected {allowed}")
    for key, (types, required) in spec.items():
        if key not in request:
            if required:
                raise ControlError(f"{cmd}: missing parameter {key!r}")
            continue
        value = request[key]
        if isinstance(value, bool) or not isinstance(value, types):
            names = " or ".join(t.__name__ for t in types)
            raise ControlError(f"{cmd}: {key}: expected {names}, got {type(value).__name__}")
        if isinstance(value, str):
            _check_text(cmd, key, value)
    if cmd == "trial.start" and request["repetition"] < 1:
        raise ControlError("trial.start: repetition: expected an integer >= 1")
    if cmd == "mark" and request["task_point"] < 0:
        raise ControlError("mark: task_point: expected an integer >= 0")
    if cmd == "bias.capture" and "seconds" in request and not 0 < request["seconds"] <= 60:
        raise ControlError("bias.capture: seconds: expected a number in (0, 60]")
    return request


@dataclass
class SessionState:
    """Which commands are allowed now: idle → session → trial → session → idle.

    ``check(request)`` raises ControlError for a command out of order;
    ``apply(request)`` moves the state. Kept apart from the socket so it is
    tested on its own.
    """

    session: dict[str, Any] | None = None
    trial: dict[str, Any] | None = None
    marks: list[int] = field(default_factory=list)
    variation: str | None = None

    def check(self, request: Mapping[str, Any]) -> None:
        cmd = request["cmd"]
        if cmd == "session.start" and self.session is not None:
            raise ControlError("session.start: a session is already running; send session.stop first")
        if cmd in ("trial.start", "session.stop", "bias.capture") and self.session is None:
            raise ControlError(f"{cmd}: no session is running; send session.start first")
        if cmd == "trial.start" and self.trial is not None:
            raise ControlError("trial.start: a trial is already running; send trial.stop first")
        if cmd in ("mark", "trial.stop") and self.trial is None:
            raise ControlError(f"{cmd}: no trial is running; send trial.start first")
        if cmd == "session.stop" and self.trial is not None:
            raise ControlError("session.stop: a trial is still running; send trial.stop first")
        if cmd == "bias.capture" and self.trial is not None:
            raise ControlError("bias.capture: not during a trial (the wearer must be still); send trial.stop first")
        if cmd == "bias.capture" and "variation" not in request and self.variation is None:
            raise ControlError("bias.capture: no current variation; give variation or start a trial of it first")
        if cmd == "mark" and self.marks and request["task_point"] <= self.marks[-1]:
            raise ControlError(f"mark: task_point {request['task_point']} after {self.marks[-1]}: expected increasing")

    def apply(self, request: Mapping[str, Any]) -> None:
        cmd = request["cmd"]
        if cmd == "session.start":
            self.session = {k: v for k, v in request.items() if k != "cmd"}
        elif cmd == "session.stop":
            self.session = None
            self.variation = None
        elif cmd == "trial.start":
            self.trial = {"variation": request["variation"], "repetition": request["repetition"]}
            self.variation = request["variation"]
            self.marks = []
        elif cmd == "trial.stop":
            self.trial = None
        elif cmd == "mark":
            self.marks.append(request["task_point"])


Handler = Callable[[dict[str, Any]], dict[str, Any]]


class ControlServer:
    """Serve the control protocol on a Unix socket; `handler(request) -> reply fields` runs per request.

    Each client gets a thread; a handler exception becomes an error reply.
    """

    def __init__(self, path: str | Path, handler: Handler) -> None:
        self.path = resolve_socket_path(path)
        self.handler = handler
        self._sock: socket.socket | None = None
        self._thread: threading.Thread | None = None
        self._stop = threading.Event()
        self.requests = 0
        self.errors = 0
        self._lock = threading.Lock()

    def start(self) -> None:
        check_socket_path(self.path)
        try:
            self.path.parent.mkdir(mode=0o700, parents=True, exist_ok=True)
        except OSError as exc:
            raise ControlError(f"{self.path}: cannot create its directory ({exc.strerror or exc})") from None
        if self.path.parent == Path(f"/tmp/rhhi-{os.getuid()}"):  # the fallback runtime directory: ours alone
            info = os.lstat(self.path.parent)
            if not stat.S_ISDIR(info.st_mode) or info.st_uid != os.getuid() or info.st_mode & 0o077:
                raise ControlError(f"{self.path.parent}: expected a directory of this user's with mode 0700")
        self._remove_stale()
        sock = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
        old_umask = os.umask(0o177)  # the socket is created 0600: only the lab user may drive the daemon
        try:
            sock.bind(str(self.path))
            os.chmod(self.path, 0o600)
        except OSError as exc:
            sock.close()
            raise ControlError(f"{self.path}: cannot create the control socket ({exc.strerror or exc})") from None
        finally:
            os.umask(old_umask)
        sock.listen(LISTEN_BACKLOG)
        sock.settimeout(0.2)
        self._sock = sock
        self._thread = threading.Thread(target=self._accept_loop, name="rhhi-control", daemon=True)
        self._thread.start()

    def _remove_stale(self) -> None:
        """Remove the socket of a dead daemon at our path; refuse anything that is not a socket."""
        try:
            info = os.lstat(self.path)
        except FileNotFoundError:
            return
        except OSError as exc:
            raise ControlError(f"{self.path}: cannot check it ({exc.strerror or exc})") from None
        if not stat.S_ISSOCK(info.st_mode):
            raise ControlError(
                f"{self.path}: exists and is not a socket; refusing to replace it (give another --socket "
                "or control.socket_path)"
            )
        probe = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
        try:
            probe.connect(str(self.path))
        except OSError:
            with contextlib.suppress(FileNotFoundError):
                self.path.unlink()  # stale socket of a dead daemon
        else:
            raise ControlError(f"{self.path}: another daemon is already listening there")
        finally:
            probe.close()

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2)
        if self._sock is not None:
            self._sock.close()
        with contextlib.suppress(FileNotFoundError):
            self.path.unlink()

    def _accept_loop(self) -> None:
        assert self._sock is not None
        while not self._stop.is_set():
            try:
                conn, _ = self._sock.accept()
            except TimeoutError:
                continue
            except OSError:
                return
            threading.Thread(target=self._serve, args=(conn,), name="rhhi-control-client", daemon=True).start()

    def handle_line(self, line: bytes) -> dict[str, Any]:
        """One request line → its reply (never raises)."""
        with self._lock:
            self.requests += 1
        try:
            request = parse_request(line)
            reply = self.handler(request)
            return {"ok": True, **reply}
        except ControlError as exc:
            with self._lock:
                self.errors += 1
            return {"ok": False, "error": str(exc)}
        except BaseException as exc:  # a bug (or a SystemExit of plugin code) must not take the socket down
            with self._lock:
                self.errors += 1
            return {"ok": False, "error": f"internal error: {type(exc).__name__}: {exc}"}

    def _serve(self, conn: socket.socket) -> None:
        conn.settimeout(0.5)
        buffer = b""
        discarding = False
        with conn:
            while not self._stop.is_set():
                try:
                    chunk = conn.recv(65536)
                except TimeoutError:
                    continue
                except OSError:
                    return
                if not chunk:
                    return
                buffer += chunk
                while True:
                    newline = buffer.find(b"\n")
                    if newline < 0:
                        if len(buffer) > MAX_LINE_BYTES:
                            if not discarding:
                                error = f"request: line exceeds the {MAX_LINE_BYTES}-byte limit"
                                self._reply(conn, {"ok": False, "error": error})
                                with self._lock:
                                    self.errors += 1
                            discarding = True
                            buffer = b""
                        break
                    line, buffer = buffer[:newline], buffer[newline + 1 :]
                    if discarding:  # the tail of an over-long line
                        discarding = False
                        continue
                    if line.strip():
                        self._reply(conn, self.handle_line(line))

    @staticmethod
    def _reply(conn: socket.socket, reply: Mapping[str, Any]) -> None:
        with contextlib.suppress(OSError):
            conn.sendall(json.dumps(reply, default=str).encode() + b"\n")


def check_socket_path(path: Path) -> None:
    """The AF_UNIX limit, as one line rather than an OSError from bind/connect."""
    size = len(os.fsencode(path))
    if size > MAX_SOCKET_PATH_BYTES:
        raise ControlError(f"{path}: a Unix socket path of at most {MAX_SOCKET_PATH_BYTES} bytes, got {size}")


def check_socket_target(path: str | Path) -> Path:
    """What ControlServer.start would refuse about `path` (too long, not a socket), checked early; resolved."""
    resolved = resolve_socket_path(path)
    check_socket_path(resolved)
    with contextlib.suppress(OSError):
        if not stat.S_ISSOCK(os.lstat(resolved).st_mode):
            raise ControlError(
                f"{resolved}: exists and is not a socket; refusing to replace it (give another --socket "
                "or control.socket_path)"
            )
    return resolved


class ControlClient:
    """A client of the control socket (what `rhhi daq ctl` uses)."""

    def __init__(self, path: str | Path, timeout_s: float = 10.0) -> None:
        if not (timeout_s > 0 and timeout_s < float("inf")):
            raise ControlError(f"timeout: expected a number of seconds > 0, got {timeout_s}")
        self.path = resolve_socket_path(path)
        self.timeout_s = timeout_s
        self._sock: socket.socket | None = None
        self._buffer = b""

    def __enter__(self) -> ControlClient:
        self.connect()
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def connect(self) -> None:
        """Connect, retrying while the daemon's backlog is full (EAGAIN) within the timeout."""
        check_socket_path(self.path)
        with contextlib.suppress(OSError):
            owner = os.stat(self.path).st_uid
            if owner != os.getuid():
                raise ControlError(f"{self.path}: the socket belongs to another user (uid {owner}); not connecting")
        deadline = time.monotonic() + self.timeout_s
        delay = 0.005
        while True:
            sock = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
            sock.settimeout(self.timeout_s)
            try:
                sock.connect(str(self.path))
            except OSError as exc:
                sock.close()
                if exc.errno == errno.EAGAIN and time.monotonic() + delay < deadline:
                    time.sleep(delay)  # the listen backlog is full: the daemon is accepting, try again
                    delay = min(2 * delay, 0.1)
                    continue
                reason = exc.strerror or exc
                raise ControlError(
                    f"{self.path}: cannot reach the daemon ({reason}); is `rhhi daq run` running?"
                ) from None
            self._sock = sock
            return

    def close(self) -> None:
        if self._sock is not None:
            self._sock.close()
            self._sock = None

    def send_line(self, line: bytes) -> dict[str, Any]:
        if self._sock is None:
            self.connect()
        assert self._sock is not None
        try:
            self._sock.sendall(line.rstrip(b"\n") + b"\n")
            while b"\n" not in self._buffer:
                chunk = self._sock.recv(65536)
                if not chunk:
                    raise ControlError(f"{self.path}: the daemon closed the connection")
                self._buffer += chunk
        except TimeoutError:
            raise ControlError(f"{self.path}: no reply within {self.timeout_s} s") from None
        except OSError as exc:
            raise ControlError(f"{self.path}: the connection to the daemon failed ({exc.strerror or exc})") from None
        line_out, self._buffer = self._buffer.split(b"\n", 1)
        try:
            reply = json.loads(line_out)
        except ValueError:
            raise ControlError(f"{self.path}: the daemon's reply is not JSON") from None
        if not isinstance(reply, dict):
            raise ControlError(f"{self.path}: the daemon's reply is not a JSON object")
        return reply

    def request(self, cmd: str, **params: Any) -> dict[str, Any]:
        return self.send_line(json.dumps({"cmd": cmd, **params}).encode())
