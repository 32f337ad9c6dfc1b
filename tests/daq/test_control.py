"""daq.control: request parsing, session order, the Unix socket server with garbage thrown at it."""

from __future__ import annotations

import json
import os
import socket
import stat

import pytest
from hypothesis import given
from hypothesis import strategies as st

from daq.control import MAX_LINE_BYTES, ControlClient, ControlServer, SessionState, parse_request
from daq.errors import ControlError


def test_parse_request_accepts_every_documented_command():
    examples = [
        {"cmd": "status"},
        {"cmd": "session.start", "pair": "A01", "persona": "P1", "task": "cup", "subject": {"height_m": 1.7}},
        {"cmd": "trial.start", "variation": "far/internal", "repetition": 2},
        {"cmd": "mark", "task_point": 1},
        {"cmd": "trial.stop"},
        {"cmd": "bias.capture", "seconds": 5},
        {"cmd": "session.stop"},
        {"cmd": "model.load", "path": "m.npz"},
        {"cmd": "model.unload"},
        {"cmd": "prediction.enable"},
        {"cmd": "shutdown"},
    ]
    for ex in examples:
        assert parse_request(json.dumps(ex).encode()) == ex


@pytest.mark.parametrize(
    ("line", "message"),
    [
        (b"{not json", "invalid JSON"),
        (b"[1, 2]", "expected a JSON object"),
        (b'{"cmd": 3}', "command name"),
        (b'{"cmd": "launch"}', "unknown command"),
        (b'{"cmd": "trial.start", "variation": "v"}', "missing parameter 'repetition'"),
        (b'{"cmd": "trial.start", "variation": "v", "repetition": "2"}', "repetition: expected int"),
        (b'{"cmd": "trial.start", "variation": "v", "repetition": 0}', ">= 1"),
        (b'{"cmd": "trial.start", "variation": "v", "repetition": true}', "expected int"),
        (b'{"cmd": "status", "verbose": 1}', "unknown parameter"),
        (b"\xff\xfe", "UTF-8"),
        (b"x" * (MAX_LINE_BYTES + 1), "limit"),
    ],
)
def test_parse_request_rejects_with_one_line(line, message):
    with pytest.raises(ControlError, match=message) as info:
        parse_request(line)
    assert "\n" not in str(info.value)


@given(st.binary(max_size=300))
def test_parse_request_on_arbitrary_bytes_raises_only_control_error(data):
    try:
        parse_request(data)
    except ControlError:
        pass


@given(
    st.recursive(
        st.none() | st.booleans() | st.integers() | st.text(max_size=8),
        lambda c: st.lists(c, max_size=3) | st.dictionaries(st.text(max_size=6), c, max_size=3),
    )
)
def test_parse_request_on_arbitrary_json_raises_only_control_error(value):
    try:
        parse_request(json.dumps(value).encode())
    except ControlError:
        pass


def test_session_state_enforces_the_order():
    s = SessionState()

    def do(**req):
        s.check(req)
        s.apply(req)

    with pytest.raises(ControlError, match="no session"):
        s.check({"cmd": "trial.start", "variation": "v", "repetition": 1})
    do(cmd="session.start", pair="A", persona="P1", task="cup")
    with pytest.raises(ControlError, match="already running"):
        s.check({"cmd": "session.start", "pair": "A", "persona": "P1", "task": "cup"})
    with pytest.raises(ControlError, match="no trial"):
        s.check({"cmd": "mark", "task_point": 0})
    with pytest.raises(ControlError, match="no current variation"):
        s.check({"cmd": "bias.capture"})
    do(cmd="trial.start", variation="v", repetition=1)
    with pytest.raises(ControlError, match="not during a trial"):
        s.check({"cmd": "bias.capture"})
    do(cmd="mark", task_point=0)
    with pytest.raises(ControlError, match="increasing"):
        s.check({"cmd": "mark", "task_point": 0})
    with pytest.raises(ControlError, match="still running"):
        s.check({"cmd": "session.stop"})
    do(cmd="trial.stop")
    s.check({"cmd": "bias.capture"})  # the current variation is known now
    do(cmd="session.stop")
    assert s.session is None and s.trial is None


@pytest.fixture
def server(tmp_path):
    state = SessionState()

    def handler(request):
        state.check(request)
        state.apply(request)
        if request["cmd"] == "status":
            return {"session": state.session, "trial": state.trial}
        if request["cmd"] == "shutdown":
            raise RuntimeError("handler bug")
        return {}

    path = tmp_path / "ctl.sock"
    srv = ControlServer(path, handler)
    srv.start()
    yield srv, state
    srv.stop()


def test_socket_is_private_to_its_user(server):
    srv, _ = server
    assert stat.S_IMODE(os.stat(srv.path).st_mode) == 0o600


def test_client_round_trip_and_errors_change_nothing(server):
    srv, state = server
    with ControlClient(srv.path) as c:
        assert c.request("session.start", pair="A01", persona="P1", task="cup")["ok"]
        bad = c.request("trial.start", variation="v")
        assert bad == {"ok": False, "error": "trial.start: missing parameter 'repetition'"}
        assert state.trial is None
        assert c.send_line(b"garbage")["ok"] is False
        assert c.request("mark", task_point=0)["error"].startswith("mark: no trial")
        reply = c.request("shutdown")  # a handler exception becomes an error reply
        assert reply["ok"] is False and "internal error" in reply["error"]
        status = c.request("status")
        assert status["ok"] and status["session"]["pair"] == "A01"
    assert srv.errors == 4


def test_an_over_long_line_is_refused_and_the_connection_keeps_working(server):
    srv, _ = server
    sock = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
    sock.connect(str(srv.path))
    sock.settimeout(5)
    sock.sendall(b"a" * (MAX_LINE_BYTES + 10) + b"\n" + b'{"cmd": "status"}\n')
    replies = b""
    while replies.count(b"\n") < 2:
        replies += sock.recv(65536)
    first, second = (json.loads(x) for x in replies.splitlines()[:2])
    assert first["ok"] is False and "limit" in first["error"]
    assert second["ok"] is True
    sock.close()


def test_a_second_server_on_the_same_path_is_refused(server):
    srv, _ = server
    with pytest.raises(ControlError, match="already listening"):
        ControlServer(srv.path, lambda r: {}).start()


def test_stale_socket_file_is_replaced(tmp_path):
    path = tmp_path / "stale.sock"
    s = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
    s.bind(str(path))
    s.close()  # leaves the file behind, nobody listening
    srv = ControlServer(path, lambda r: {"pong": True})
    srv.start()
    try:
        with ControlClient(path) as c:
            assert c.request("status") == {"ok": True, "pong": True}
    finally:
        srv.stop()


def test_client_error_when_no_daemon(tmp_path):
    with pytest.raises(ControlError, match="cannot reach the daemon"):
        ControlClient(tmp_path / "none.sock").request("status")


# ---------------------------------------------------------------- issue 15: nothing deleted, 100 clients, bad text


@pytest.mark.parametrize("kind", ["file", "directory", "symlink"])
def test_a_path_that_is_not_a_socket_is_refused_and_left_alone(tmp_path, kind):
    """Issue 15 item 6: `--socket PATH` used to unlink a regular file given by mistake."""
    path = tmp_path / "notes.txt"
    if kind == "file":
        path.write_text("a week of notes")
    elif kind == "directory":
        path.mkdir()
    else:
        (tmp_path / "target").write_text("x")
        path.symlink_to(tmp_path / "target")
    with pytest.raises(ControlError, match="exists and is not a socket; refusing to replace it"):
        ControlServer(path, lambda r: {}).start()
    assert path.exists() or path.is_symlink()
    if kind == "file":
        assert path.read_text() == "a week of notes"


def test_the_default_socket_is_in_the_users_private_runtime_directory(tmp_path, monkeypatch):
    from daq.config import load_config
    from daq.control import resolve_socket_path

    default = load_config().control.socket_path
    monkeypatch.setenv("XDG_RUNTIME_DIR", str(tmp_path))
    assert resolve_socket_path(default) == tmp_path / "rhhi-daq.sock"
    monkeypatch.delenv("XDG_RUNTIME_DIR")
    fallback = resolve_socket_path(f"$XDG_RUNTIME_DIR/test-{os.getpid()}.sock")
    assert fallback.parent == type(tmp_path)(f"/tmp/rhhi-{os.getuid()}")
    srv = ControlServer(fallback, lambda r: {})
    srv.start()
    try:
        assert stat.S_IMODE(os.stat(fallback.parent).st_mode) == 0o700
    finally:
        srv.stop()
    assert resolve_socket_path("/run/x.sock") == type(tmp_path)("/run/x.sock")


def test_socket_paths_over_the_unix_limit_are_one_line(tmp_path):
    long = tmp_path / ("s" * 120)
    with pytest.raises(ControlError, match="at most 107 bytes"):
        ControlServer(long, lambda r: {}).start()
    with pytest.raises(ControlError, match="at most 107 bytes"):
        ControlClient(long).request("status")
    with pytest.raises(ControlError, match="timeout: expected a number of seconds > 0"):
        ControlClient(tmp_path / "x.sock", timeout_s=-1)


def test_a_hundred_clients_at_once_all_get_their_reply(tmp_path):
    """Issue 15 item 10: 38 of 50 simultaneous `status` calls failed with EAGAIN (backlog 8)."""
    import threading

    gate = threading.Event()

    def slow_status(request):
        gate.wait(0.2)  # replies come late: connections pile up in the backlog
        return {"pong": True}

    srv = ControlServer(tmp_path / "busy.sock", slow_status)
    srv.start()
    results: list[object] = []
    lock = threading.Lock()

    def call():
        try:
            with ControlClient(srv.path, timeout_s=60.0) as c:
                reply = c.request("status")
        except ControlError as exc:
            reply = str(exc)
        with lock:
            results.append(reply)

    threads = [threading.Thread(target=call) for _ in range(100)]
    try:
        for t in threads:
            t.start()
        for t in threads:
            t.join(120)
    finally:
        srv.stop()
    assert results == [{"ok": True, "pong": True}] * 100


@pytest.mark.parametrize(
    ("request_", "message"),
    [
        ({"cmd": "session.start", "pair": "p" * 300, "persona": "P1", "task": "cup"}, "pair: expected at most 64"),
        ({"cmd": "trial.start", "variation": "V\x1b[2J", "repetition": 1}, "variation: expected printable text"),
        ({"cmd": "session.start", "pair": " ", "persona": "P1", "task": "cup"}, "pair: expected a non-empty name"),
        ({"cmd": "model.load", "path": "a\x00b"}, "path: expected printable text"),
    ],
)
def test_bad_text_parameters_are_refused_at_the_request(request_, message):
    """Issue 15 item 12: refused when parsed, not as an internal error after the work."""
    with pytest.raises(ControlError, match=message):
        parse_request(json.dumps(request_).encode())
    notes = {"cmd": "session.start", "pair": "3", "persona": "P1", "task": "cup", "notes": "line one\nline two"}
    assert parse_request(json.dumps(notes).encode())["notes"] == "line one\nline two"
