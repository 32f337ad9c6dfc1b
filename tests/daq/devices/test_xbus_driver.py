"""The Xbus tracker driver's message handling and its behaviour on a silent serial port."""

from __future__ import annotations

import os
import struct
import time
import tty

import numpy as np

from daq.devices import xbus, xbus_codec


def mtdata2(counter: int, quat=(1.0, 0.0, 0.0, 0.0), stf: int = 0) -> xbus_codec.XbusMessage:
    payload = struct.pack(">HBH", 0x1020, 2, counter) + struct.pack(">HBI", 0x1060, 4, stf)
    if quat is not None:
        payload += struct.pack(">HB4f", 0x2010, 16, *quat)
    (msg,) = xbus_codec.XbusParser().feed(xbus_codec.build_message(xbus_codec.MID_MTDATA2, payload))
    return msg


def test_counter_gaps_wrap_duplicates_and_bad_payloads() -> None:
    got = []
    drv = xbus.XbusTrackerDriver("/nonexistent", "t", sink=got.append)
    for c in (65533, 65534, 65535, 0, 3, 3, 2):
        drv.handle_message(mtdata2(c, stf=c * 100), host_ns=c)
    assert [g.packet_counter for g in got] == [65533, 65534, 65535, 0, 3]
    assert drv.lost == 2 and drv.dropped["duplicate"] == 1 and drv.dropped["out_of_order"] == 1
    drv.handle_message(mtdata2(4, quat=None), 5)
    drv.handle_message(xbus_codec.XbusMessage(0xFF, xbus_codec.MID_MTDATA2, struct.pack(">HBH", 0x2010, 16, 1)), 6)
    drv.handle_message(xbus_codec.XbusMessage(0xFF, xbus_codec.MID_ERROR, bytes([0x04])), 7)
    drv.handle_message(xbus_codec.XbusMessage(0xFF, 0x99, b""), 8)
    assert drv.dropped["no_quaternion"] == 1 and drv.dropped["malformed"] == 1
    assert drv.dropped["device_error"] == 1 and drv.dropped["unexpected_message"] == 1
    assert "invalid message" in drv.errors[-1] and "announces 16 bytes" in drv.errors[-2]
    np.testing.assert_array_equal(got[0].quaternion, [1, 0, 0, 0])
    assert got[0].sample_time_fine == 6553300 and got[0].tracker == "t"
    assert drv.counters()["received"] == 5


def test_silent_port_times_out_and_is_retried(tmp_path) -> None:
    master, slave = os.openpty()
    tty.setraw(slave)
    try:
        drv = xbus.XbusTrackerDriver(os.ttyname(slave), "quiet", reply_timeout_s=0.05, reopen_interval_s=0.02)
        with drv:
            deadline = time.monotonic() + 3
            while drv.port_errors < 2 and time.monotonic() < deadline:
                time.sleep(0.01)
        c = drv.counters()
        assert c["port_errors"] >= 2 and not c["connected"] and c["received"] == 0
        assert "no acknowledgement" in c["last_error"] and "MID 0x30" in c["last_error"]
        # what the driver wrote: GoToConfig, twice per attempt
        os.set_blocking(master, False)
        written = os.read(master, 4096)
        assert written.startswith(bytes.fromhex("faff3000d1faff3000d1"))
    finally:
        os.close(master)
        os.close(slave)


def test_missing_port_is_reported_not_raised() -> None:
    drv = xbus.XbusTrackerDriver("/dev/does-not-exist-rhhi", "gone", reopen_interval_s=0.02)
    with drv:
        deadline = time.monotonic() + 2
        while drv.port_errors < 1 and time.monotonic() < deadline:
            time.sleep(0.01)
    assert drv.port_errors >= 1 and "does-not-exist" in drv.counters()["last_error"]


def test_non_finite_or_zero_norm_quaternions_are_counted_and_dropped() -> None:
    """Issue 15 item 13: NaN/inf or zero-norm quaternions used to reach the kinematics."""
    got = []
    drv = xbus.XbusTrackerDriver("/nonexistent", "t", sink=got.append)
    bad = [(float("nan"), 0.0, 0.0, 0.0), (float("inf"), 0.0, 0.0, 0.0), (0.0, 0.0, 0.0, 0.0), (1e30, 0, 0, 0)]
    for c, quat in enumerate(bad):
        drv.handle_message(mtdata2(c, quat=quat), host_ns=c)
    drv.handle_message(mtdata2(len(bad), quat=(0.0, 0.0, 0.0, 1.0)), host_ns=10)
    assert drv.dropped["bad_quaternion"] == 4 and [g.packet_counter for g in got] == [4]
    assert drv.lost == 0  # dropped as bad, not lost on the wire
