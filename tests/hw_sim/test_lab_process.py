"""SimulatedLab(own_process=True): the simulators in a child process, CAN in a private network namespace (daq.netns)."""

from __future__ import annotations

import json
import socket

import numpy as np
import pytest

from daq import netns
from daq.config import load_config
from daq.recording import read_session
from hw_sim.clock import SimClock
from hw_sim.errors import SimError
from hw_sim.lab import SimulatedLab

pytestmark = pytest.mark.skipif(netns.unavailable_reason() is not None, reason=str(netns.unavailable_reason()))


def test_a_clock_with_the_same_origin_reads_the_same_time() -> None:
    a = SimClock(speed=3.0)
    b = SimClock(speed=3.0, real0_ns=a.real0_ns)
    assert abs(a.now() - b.now()) < 0.01


@pytest.mark.slow
def test_the_daemon_records_the_child_s_simulators_and_the_child_ends(tmp_path) -> None:
    from rhhi.simulated_daemon import run_simulated_daemon

    reply, daemon, lab = run_simulated_daemon(tmp_path, 1.0, 16.0, progress=False, own_process=True)
    assert lab.own_process and lab._child is None  # stopped: the process is gone, its counts kept
    assert netns.lookup(lab.can_group) is None
    sent = lab.sent_counts()
    received = daemon.device_counters()["rft80"]["sensors"]
    for name, counters in received.items():
        # every frame the child sent while the daemon listened (it stops first: a few in flight at the end)
        assert counters["received"] >= 0.98 * sent[f"rft/{name}"] > 0
    session = read_session(reply["path"])
    assert session.trials and session.trials[0].tau.shape[0] > 100
    truth = np.array([lab.ground_truth_tau(t) for t in session.trials[0].t_ns])
    assert np.all(np.isfinite(truth))  # the parent's timeline is the child's: ground truth at every tick


@pytest.mark.slow
def test_at_twice_real_time_the_wrenches_are_timed_on_the_simulated_clock(tmp_path, monkeypatch) -> None:
    """Over udp_multicast a frame carries the time the host received it, in real seconds; the daemon's clock
    runs at the lab's speed. Mapped as clock seconds, every wrench fell behind by half the session's age,
    and the demo's ×2 sessions had all three wrenches missing on every tick."""
    from daq.daemon import Daemon
    from rhhi.simulated_daemon import run_simulated_daemon

    lags: list[float] = []
    push = Daemon._push

    def pushed(self: Daemon, stream: str, t_ns: int, value: object, arrival_ns: int) -> None:
        if stream == "w/clavicle":
            lags.append((arrival_ns - t_ns) / 1e9)
        push(self, stream, t_ns, value, arrival_ns)

    monkeypatch.setattr(Daemon, "_push", pushed)
    reply, daemon, _ = run_simulated_daemon(tmp_path, 2.0, 12.0, progress=False, own_process=True)
    assert len(lags) > 500
    # mapped onto the clock, a wrench is stamped before its arrival by the transport's delay, not by seconds
    median = float(np.median(lags))
    assert 0.0 <= median < 0.2, f"wrenches mapped {median:.2f} s before their arrival (median)"
    resets = read_session(reply["path"]).diagnostics[-1][1]["clock_resets"]
    assert not any(resets.get(f"w/{s}", 0) for s in ("clavicle", "upper_arm", "forearm")), resets


def test_the_child_s_can_bus_is_not_on_the_host_network() -> None:
    lab = SimulatedLab(load_config(), duration_s=5.0, own_process=True)
    try:
        cfg = lab.start()
        assert cfg.can.interface == "udp_multicast" and netns.lookup(cfg.can.channel)
        # a socket of this (host) namespace joined to the group hears nothing of the child's bus
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
            s.bind(("", 43113))
            try:
                s.setsockopt(
                    socket.IPPROTO_IP,
                    socket.IP_ADD_MEMBERSHIP,
                    socket.inet_aton(cfg.can.channel) + socket.inet_aton("127.0.0.1"),
                )
            except OSError:
                pass  # no multicast on the host's loopback: it cannot hear the group at all
            s.settimeout(0.5)
            lab.script()
            with pytest.raises(TimeoutError):
                s.recv(4096)
    finally:
        lab.stop()
    assert lab._child is None


def test_faults_reach_the_simulators_process_as_json() -> None:
    from hw_sim.faults import MvnFaults, Rft80Faults, XbusFaults
    from hw_sim.lab import LabFaults

    faults = LabFaults(
        rft80={"forearm": Rft80Faults(seed=3, silences=((9.0, 2.0),), reboot_after_silence=True)},
        xbus={"upper_arm": XbusFaults(vanishes=((12.0, 1.0),), drop_probability=0.25)},
        mvn=MvnFaults(split_into=3),
    )
    assert LabFaults.from_json(json.loads(json.dumps(faults.to_json()))) == faults
    assert LabFaults.from_json({}) == LabFaults()
    with pytest.raises(SimError, match="not a fault description"):
        LabFaults.from_json({"rft80": {"forearm": {"silence": []}}})


def test_static_poses_stay_in_process() -> None:
    lab = SimulatedLab(load_config(), duration_s=5.0, own_process=True)
    try:
        with pytest.raises(SimError, match="in this process only"):
            lab.hold_pose(None)
    finally:
        lab.stop()  # never started: its end of input stops the child
    assert lab._child is None
