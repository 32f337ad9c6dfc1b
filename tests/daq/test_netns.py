"""daq.netns and `rhhi daq run --simulate`'s choice of where the simulators run."""

from __future__ import annotations

import argparse
import os

import pytest

from daq import netns
from daq.commands import acquisition


class _Provider:
    def __init__(self, config, *, speed, seed, pair, task, duration_s=None, own_process=False) -> None:
        pass


class _OldProvider:
    def __init__(self, config, *, speed, seed, pair, task, duration_s=None) -> None:
        pass


def test_own_process_unless_asked_or_impossible(monkeypatch, capsys) -> None:
    monkeypatch.setattr(netns, "unavailable_reason", lambda: None)
    assert acquisition.own_process(argparse.Namespace(in_process=False), _Provider)
    assert not acquisition.own_process(argparse.Namespace(in_process=True), _Provider)
    assert not acquisition.own_process(argparse.Namespace(in_process=False), _OldProvider)  # a provider without it
    assert capsys.readouterr().err == ""
    monkeypatch.setattr(netns, "unavailable_reason", lambda: "needs root")
    assert not acquisition.own_process(argparse.Namespace(in_process=False), _Provider)
    err = capsys.readouterr().err
    assert "warning" in err and "needs root" in err and "in this process" in err


def test_the_registry_names_a_group_s_namespace() -> None:
    netns.register("239.1.2.3", "/proc/1/ns/net")
    assert netns.lookup("239.1.2.3") == "/proc/1/ns/net"
    netns.unregister("239.1.2.3")
    assert netns.lookup("239.1.2.3") is None


@pytest.mark.skipif(netns.unavailable_reason() is not None, reason=str(netns.unavailable_reason()))
def test_open_in_runs_in_that_namespace_and_leaves_this_thread_where_it_was() -> None:
    import subprocess
    import sys

    code = (
        "import sys; sys.path.insert(0, sys.argv[1]); from daq import netns; "
        "netns.enter_new(); print(1, flush=True); input()"
    )
    root = os.path.dirname(os.path.dirname(netns.__file__))
    child = subprocess.Popen(
        [sys.executable, "-c", code, root], stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True
    )
    try:
        assert child.stdout.readline().strip() == "1"
        mine = os.readlink("/proc/thread-self/ns/net")
        theirs = netns.open_in(f"/proc/{child.pid}/ns/net", lambda: os.readlink("/proc/thread-self/ns/net"))
        assert theirs != mine and theirs == os.readlink(f"/proc/{child.pid}/ns/net")
        assert os.readlink("/proc/thread-self/ns/net") == mine
    finally:
        child.communicate("\n", timeout=30)
