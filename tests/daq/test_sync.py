"""daq.sync: clock mapping robust to jitter, grid resampling (linear, slerp), bounded wait."""

from __future__ import annotations

import numpy as np
import pytest

from daq.errors import DaqError
from daq.rotations import quaternion_slerp
from daq.sync import ClockMapper, CounterUnwrapper, GridResampler, StreamSpec


def test_counter_unwrapper_crosses_the_uint16_wrap():
    u = CounterUnwrapper(16)
    values = [65533, 65534, 65535, 0, 1, 2]
    assert [u.unwrap(v) for v in values] == [65533, 65534, 65535, 65536, 65537, 65538]


def test_counter_unwrapper_keeps_a_late_value_before_the_wrap():
    u = CounterUnwrapper(16)
    assert u.unwrap(65535) == 65535
    assert u.unwrap(1) == 65537
    assert u.unwrap(65534) == 65534  # reordered sample from before the wrap


@pytest.mark.parametrize("drift_ppm", [0.0, 80.0, -120.0])
def test_clock_mapper_follows_offset_and_drift_under_one_sided_jitter(drift_ppm):
    rng = np.random.default_rng(1)
    n = 6000
    device_s = np.arange(n) * 0.01  # a 100 Hz device clock
    true_host_ns = 5e12 + device_s * (1 + drift_ppm * 1e-6) * 1e9
    latency_ns = 200_000 + rng.exponential(1.5e6, n)  # >= 0.2 ms, jitter up to several ms
    mapper = ClockMapper()
    for d, h in zip(device_s, true_host_ns + latency_ns, strict=True):
        mapper.add(d, int(h))
    tail = zip(device_s[-500:], true_host_ns[-500:], strict=True)
    errors = [abs(mapper.to_host_ns(d) - (t + 200_000)) for d, t in tail]
    # the estimate sits on the lower envelope: within a fraction of a millisecond of true + min latency
    assert max(errors) < 300_000
    assert mapper.rate == pytest.approx(1 + drift_ppm * 1e-6, abs=5e-6)


def _envelope_fit(device_s, host_ns, window=4000, bins=16, max_drift=2e-4):
    """The lower-envelope line by its definition: each observation of the window binned, each bin's
    first minimum of (host − device), a least-squares line through them, clipped, moved under all."""
    d = np.asarray(device_s[-window:], dtype=float) - device_s[0]
    resid = (np.asarray(host_ns[-window:], dtype=float) - host_ns[0]) - d * 1e9
    edges = np.linspace(d[0], d[-1], bins + 1)
    idx = np.clip(np.searchsorted(edges, d, side="right") - 1, 0, bins - 1)
    ks = [np.flatnonzero(idx == b)[np.argmin(resid[idx == b])] for b in range(bins) if np.any(idx == b)]
    slope = np.clip(np.polyfit(d[ks], resid[ks], 1)[0], -max_drift * 1e9, max_drift * 1e9)
    return 1.0 + slope / 1e9, np.min(resid - slope * d)


@pytest.mark.parametrize("seed", range(6))
def test_the_clock_mappers_fit_is_the_lower_envelope_by_its_definition(seed):
    # in order, and (odd seeds) with device times that step back now and then inside the window
    rng = np.random.default_rng(seed)
    n = int(rng.integers(100, 9000))
    steps = 0.001 * (1 + 1e-4 * rng.standard_normal(n))
    if seed % 2:
        steps[rng.random(n) < 0.01] *= -2
    device_s = 50.0 + np.cumsum(steps)
    host_ns = ((device_s * (1 + 7e-5) + 3.0) * 1e9 + rng.exponential(3e5, n)).astype(np.int64)
    mapper = ClockMapper(refit_every=1)  # a fit on every observation, so the last one is over the last window
    for d, h in zip(device_s, host_ns, strict=True):
        mapper.add(float(d), int(h))
    rate, offset = _envelope_fit(device_s, host_ns)
    assert mapper.rate == pytest.approx(rate, abs=1e-12)
    assert mapper.offset_ns == pytest.approx(offset, abs=1e-3)


def test_clock_mapper_needs_an_observation():
    with pytest.raises(DaqError, match="no observation"):
        ClockMapper().to_host_ns(0.0)


def test_slerp_halfway_between_identity_and_90_degrees_about_z():
    q0 = np.array([1.0, 0, 0, 0])
    q1 = np.array([np.cos(np.pi / 4), 0, 0, np.sin(np.pi / 4)])
    mid = quaternion_slerp(q0, q1, 0.5)
    np.testing.assert_allclose(mid, [np.cos(np.pi / 8), 0, 0, np.sin(np.pi / 8)], atol=1e-12)
    # takes the short arc when given the antipodal representation
    np.testing.assert_allclose(quaternion_slerp(q0, -q1, 0.5), mid, atol=1e-12)


def test_grid_resampler_interpolates_each_stream_onto_the_grid():
    rs = GridResampler([StreamSpec("fast"), StreamSpec("slow"), StreamSpec("rot", "quaternion")], rate_hz=100)
    ticks = []
    t_fast = np.arange(0, 2_000_000_000, 1_000_000)  # 1 kHz, offset 0.3 ms
    t_slow = np.arange(0, 2_000_000_000, 16_666_667)  # 60 Hz
    events = [(t + 300_000, "fast") for t in t_fast] + [(t + 700_000, "slow") for t in t_slow]
    events += [(t + 500_000, "rot") for t in np.arange(0, 2_000_000_000, 10_000_000)]
    for t, name in sorted(events):
        if name == "rot":
            angle = t * 1e-9
            value = np.array([np.cos(angle / 2), 0, 0, np.sin(angle / 2)])
        else:
            value = np.array([t * 1e-9, 2.0 * t * 1e-9])
        rs.push(name, int(t), value)
        ticks.extend(rs.poll(int(t)))
    assert len(ticks) > 150
    times = np.array([tk.t_ns for tk in ticks])
    assert np.all(np.diff(times) == 10_000_000)  # no tick skipped
    for tk in ticks:
        assert tk.missing == ()
        np.testing.assert_allclose(tk.values["fast"], [tk.t_ns * 1e-9, 2 * tk.t_ns * 1e-9], atol=1e-12)
        np.testing.assert_allclose(tk.values["slow"], [tk.t_ns * 1e-9, 2 * tk.t_ns * 1e-9], atol=1e-12)
        angle = tk.t_ns * 1e-9
        np.testing.assert_allclose(tk.values["rot"], [np.cos(angle / 2), 0, 0, np.sin(angle / 2)], atol=1e-9)


def test_grid_resampler_emits_after_the_bounded_wait_and_names_the_silent_stream():
    rs = GridResampler([StreamSpec("a"), StreamSpec("b")], rate_hz=100, max_wait_s=0.05)
    rs.push("a", 1_000_000, np.array([1.0]))
    rs.push("b", 1_000_000, np.array([2.0]))
    for k in range(2, 40):  # b goes silent after its first sample
        rs.push("a", k * 5_000_000, np.array([float(k)]))
    assert rs.poll(55_000_000) == []  # the first tick (10 ms) has waited only 45 ms
    ticks = rs.poll(200_000_000)
    assert ticks, "ticks past the bounded wait are emitted"
    assert all(tk.missing == ("b",) for tk in ticks)
    np.testing.assert_allclose(ticks[0].values["b"], [2.0])  # last value held
    assert rs.counters()["ticks_with_missing"] == len(ticks)


def test_a_stream_working_through_a_backlog_is_waited_for_and_a_quiet_one_is_not():
    """A reader 0.3 s behind that is delivering (its samples arrive now) is late, not gone; one that has
    delivered nothing for the bounded wait is given up on. Before, both expired after max_wait and a
    backlog became ticks with a held value."""
    rs = GridResampler([StreamSpec("a"), StreamSpec("b")], rate_hz=100, max_wait_s=0.05, max_backlog_s=1.0)
    for k in range(0, 100):  # a is on time up to 0.5 s
        rs.push("a", k * 5_000_000, np.array([float(k)]), arrival_ns=k * 5_000_000)
    now = 500_000_000
    rs.push("b", 1_000_000, np.array([0.0]), arrival_ns=now - 1_000_000)  # b: its backlog, arriving now
    assert rs.poll(now) == []  # the first tick has waited 490 ms, but b is delivering
    for k in range(1, 21):  # the rest of b's backlog (every 10 ms, as sampled), arriving now
        rs.push("b", 1_000_000 + k * 10_000_000, np.array([k / 20]), arrival_ns=now)
    ticks = rs.poll(now)
    assert [tk.t_ns for tk in ticks] == [10_000_000 * k for k in range(1, 21)]
    assert all(tk.missing == () for tk in ticks)
    quiet = rs.poll(now + 60_000_000)  # b has been quiet for 60 ms: given up on
    assert quiet and all(tk.missing == ("b",) for tk in quiet if tk.t_ns <= 495_000_000)
    assert quiet[-1].t_ns > 495_000_000


def test_after_a_stall_of_the_caller_no_stream_is_given_up_on_until_the_hold_ends():
    rs = GridResampler([StreamSpec("a"), StreamSpec("b")], rate_hz=100, max_wait_s=0.05)
    rs.push("a", 1_000_000, np.array([0.0]), arrival_ns=1_000_000)
    rs.push("b", 1_000_000, np.array([0.0]), arrival_ns=1_000_000)
    for k in range(1, 31):  # a keeps sampling every 10 ms up to 0.3 s
        rs.push("a", 1_000_000 + k * 10_000_000, np.array([k / 30]), arrival_ns=2_000_000)
    assert rs.poll(400_000_000, hold_until_ns=450_000_000) == []  # the readers have not had their turn
    ticks = rs.poll(460_000_000, hold_until_ns=450_000_000)
    assert len(ticks) == 41 and all(tk.missing == ("b",) for tk in ticks if tk.t_ns <= 300_000_000)


def test_a_hole_in_a_stream_is_missing_even_when_the_grid_reaches_it_after_the_samples_beyond_it():
    """A sensor silent for 0.5 s whose samples after the silence are already in when a late grid gets there:
    the ticks in the hole name it in missing (held value), as a grid on time would have; not interpolated."""
    rs = GridResampler([StreamSpec("a"), StreamSpec("b")], rate_hz=100, max_wait_s=0.05)
    for k in range(101):  # 1 s of both at 100 Hz, a silent from 0.3 s to 0.8 s
        rs.push("b", k * 10_000_000, np.array([1.0]), arrival_ns=k * 10_000_000)
        if not 300_000_000 < k * 10_000_000 < 800_000_000:
            rs.push("a", k * 10_000_000, np.array([float(k)]), arrival_ns=k * 10_000_000)
    ticks = [tk for tk in rs.poll(5_000_000_000) if tk.t_ns <= 1_000_000_000]  # 4 s late: every sample is in
    holes = [tk.t_ns for tk in ticks if "a" in tk.missing]
    assert holes == [10_000_000 * k for k in range(31, 80)]
    assert all(float(tk.values["a"][0]) == 30.0 for tk in ticks if "a" in tk.missing)  # held, not interpolated
    assert all(tk.missing == () for tk in ticks if tk.t_ns not in holes)


def test_grid_resampler_counts_out_of_order_samples_and_rejects_unknown_streams():
    rs = GridResampler([StreamSpec("a")])
    rs.push("a", 10, np.array([0.0]))
    rs.push("a", 5, np.array([0.0]))
    assert rs.counters()["late_samples"] == 1
    with pytest.raises(DaqError, match="unknown stream"):
        rs.push("zzz", 20, np.array([0.0]))


def test_clock_mapper_does_not_take_a_filling_receive_queue_for_drift():
    """A reader that falls 0.8 s behind and catches up again: the mapping stays on the true clock."""
    n = 6000
    device_s = np.arange(n) * 0.01
    true_host_ns = 7e12 + device_s * 1e9
    backlog_s = np.interp(device_s, [0, 10, 18, 24, 60], [0, 0, 0.8, 0, 0])  # fills for 8 s, drains in 6
    arrival_ns = true_host_ns + 300_000 + backlog_s * 1e9
    mapper = ClockMapper()
    errors = []
    for d, h, t in zip(device_s, arrival_ns, true_host_ns, strict=True):
        mapper.add(d, int(h))
        errors.append(mapper.to_host_ns(d) - (t + 300_000))
    assert abs(mapper.rate - 1.0) <= 2e-4
    assert max(abs(e) for e in errors) < 10_000_000  # 10 ms; a free slope stamped samples 0.3-0.65 s late


def test_device_clock_restarts_when_the_device_clock_does_and_never_maps_after_arrival():
    from daq.sync import DeviceClock

    dc = DeviceClock(jump_ns=2_000_000_000, bits=32, ticks_per_s=1000.0)
    host0 = 1_000_000_000_000
    mapped = [dc.host_ns(k * 10, host0 + k * 10_000_000 + 1_000_000) for k in range(300)]
    assert all(m <= host0 + k * 10_000_000 + 1_000_000 for k, m in enumerate(mapped))
    assert dc.resets == 0
    later = host0 + 300 * 10_000_000
    t = dc.host_ns(5, later)  # the counter started again from 0 (a device restart)
    assert dc.resets == 1
    assert abs(t - later) < 1_000_000


def test_a_push_never_waits_for_a_poll_in_progress():
    import threading
    import time

    rs = GridResampler([StreamSpec("a")], rate_hz=100)
    rs.push("a", 1_000_000, np.array([0.0]))
    with rs._lock:  # the tick thread in the middle of a batch
        done = threading.Event()
        threading.Thread(target=lambda: (rs.push("a", 2_000_000, np.array([1.0])), done.set()), daemon=True).start()
        assert done.wait(5.0), "push blocked on the poll lock"
    time.sleep(0)
    ticks = rs.poll(100_000_000)
    assert ticks and ticks[0].values["a"] is not None


def test_bias_capture_takes_only_the_ticks_inside_its_window():
    from daq.bias_capture import BiasCapture

    cap = BiasCapture(start_ns=1_000_000_000, seconds=0.5)
    for k in range(50, 170):  # 0.5 s .. 1.7 s at 100 Hz: ticks before the request are offered too
        t = k * 10_000_000
        if cap.wants(t):
            cap.offer(t, np.full((3, 6), 1.0 if t < 1_000_000_000 else 2.0))
    values = cap.wait(0.0)
    assert values is not None and values.shape == (50, 3, 6)
    assert np.all(values == 2.0)
    assert BiasCapture(0, 1.0).wait(0.01) is None  # no tick at all: no bias


def test_device_clock_keeps_its_mapping_through_a_reader_backlog_of_seconds():
    """A reader 6 s behind (a starved host) is not a device restart: the backlog keeps its sampled times."""
    from daq.sync import DeviceClock

    dc = DeviceClock(jump_ns=2_000_000_000)  # seconds, no wrap (a CAN interface's timestamps)
    host0 = 5_000_000_000_000
    for k in range(1000):  # 10 s at 100 Hz, arriving 0.5 ms late
        dc.host_ns(k * 0.01, host0 + k * 10_000_000 + 500_000)
    stalled_until = host0 + 1000 * 10_000_000 + 6_000_000_000
    errors = []
    for k in range(1000, 1700):  # 6 s of samples handed on in a burst when the reader wakes up
        arrival = max(stalled_until + (k - 1000) * 100_000, host0 + k * 10_000_000 + 500_000)
        errors.append(dc.host_ns(k * 0.01, arrival) - (host0 + k * 10_000_000 + 500_000))
    assert dc.resets == 0
    assert max(abs(e) for e in errors) < 2_000_000
