"""MVN datagram codec and the receiver's reassembly, with hand-built datagrams."""

from __future__ import annotations

import socket
import struct
import time

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from daq.devices import mvn, mvn_codec
from daq.errors import DeviceError, MvnFormatError


def header(mtype, counter, index, last, items, tc, char, size):
    # written from the protocol table, not with the codec's own struct
    return (
        b"MXTP"
        + mtype.encode()
        + counter.to_bytes(4, "big")
        + bytes([index | (0x80 if last else 0), items])
        + tc.to_bytes(4, "big")
        + bytes([char, 23, 0, 0, 0, 0])
        + size.to_bytes(2, "big")
    )


def pose_datagram(counter, segments, index=0, last=True, tc=0, char=0):
    payload = b"".join(struct.pack(">i3f4f", sid, *pos, *q) for sid, (pos, q) in segments.items())
    return header("02", counter, index, last, len(segments), tc, char, len(payload)) + payload


def joint_datagram(counter, joints, index=0, last=True, tc=0, char=0):
    payload = b"".join(struct.pack(">II3f", p, c, *a) for (p, c), a in joints.items())
    return header("20", counter, index, last, len(joints), tc, char, len(payload)) + payload


def test_parse_pose_and_joint_datagrams() -> None:
    d = mvn_codec.parse_datagram(pose_datagram(7, {9: ((0.5, 1.0, 1.5), (1.0, 0.0, 0.0, 0.0))}, tc=1234, char=2))
    assert (d.message_type, d.sample_counter, d.datagram_index, d.is_last) == ("02", 7, 0, True)
    assert (d.time_code_ms, d.character_id, d.n_segments, d.item_count, d.payload_size) == (1234, 2, 23, 1, 32)
    pos, q = d.segments[9]
    np.testing.assert_array_equal(pos, [0.5, 1.0, 1.5])
    np.testing.assert_array_equal(q, [1, 0, 0, 0])
    j = mvn_codec.parse_datagram(joint_datagram(8, {(0x0902, 0x0A01): (90.0, -5.5, 0.25)}, index=2, last=False))
    assert j.datagram_index == 2 and not j.is_last
    np.testing.assert_array_equal(j.joints[(0x0902, 0x0A01)], [90.0, -5.5, 0.25])


def test_other_types_skipped_by_payload_size() -> None:
    d = mvn_codec.parse_datagram(header("25", 1, 0, True, 1, 0, 0, 12) + bytes(12))
    assert d.message_type == "25" and d.payload == bytes(12) and not d.segments


@pytest.mark.parametrize(
    "data, match",
    [
        (b"MXTP02", "header"),
        (b"ABCD02" + bytes(18), "MXTP"),
        (header("02", 1, 0, True, 1, 0, 0, 32) + bytes(31), "payload size"),
        (header("02", 1, 0, True, 1, 0, 0, 31) + bytes(31), "multiple of 32"),
        (header("20", 1, 0, True, 1, 0, 0, 19) + bytes(19), "multiple of 20"),
        (b"MXTP\xff\xfe" + bytes(18), "ASCII"),
    ],
)
def test_malformed_datagrams_raise_mvn_format_error(data, match) -> None:
    with pytest.raises(MvnFormatError, match=match):
        mvn_codec.parse_datagram(data)


@given(st.binary(max_size=200))
def test_arbitrary_bytes_raise_only_mvn_format_error(data) -> None:
    try:
        mvn_codec.parse_datagram(data)
    except MvnFormatError:
        pass
    try:
        mvn_codec.parse_datagram(b"MXTP02" + data)
    except MvnFormatError:
        pass


_f32 = st.floats(width=32, allow_nan=False)


@given(
    st.dictionaries(
        st.integers(1, 23), st.tuples(st.tuples(_f32, _f32, _f32), st.tuples(_f32, _f32, _f32, _f32)), max_size=23
    ),
    st.integers(0, 2**32 - 1),
)
def test_valid_pose_datagram_round_trip(segments, counter) -> None:
    d = mvn_codec.parse_datagram(pose_datagram(counter, segments))
    assert d.sample_counter == counter and sorted(d.segments) == sorted(segments)
    for sid, (pos, q) in segments.items():
        assert d.segments[sid][0].tolist() == list(pos) and d.segments[sid][1].tolist() == list(q)


def test_build_header_matches_protocol_layout() -> None:
    assert mvn_codec.build_header("20", 5, 1, True, 3, 99, 4, 60) == header("20", 5, 1, True, 3, 99, 4, 60)


SEG = {i: ((0.0, 0.0, float(i)), (1.0, 0.0, 0.0, 0.0)) for i in range(1, 24)}


def split_pose(counter, parts=3, char=0):
    ids = sorted(SEG)
    chunks = [ids[i::parts] for i in range(parts)]
    return [
        pose_datagram(counter, {i: SEG[i] for i in chunk}, index=k, last=k == parts - 1, tc=counter * 10, char=char)
        for k, chunk in enumerate(chunks)
    ]


def test_reassembly_loss_late_duplicate_character_and_newest() -> None:
    got = []
    r = mvn.MvnReceiver(sink=got.append, character_id=0)
    d0 = split_pose(0)
    assert r.feed(d0[2], 1) is None and r.feed(d0[0], 2) is None  # out of order within a sample is fine
    assert r.feed(d0[0], 3) is None and r.dropped["duplicate"] == 1
    sample = r.feed(d0[1], 4)
    assert sample is not None and sorted(sample.segments) == list(range(1, 24))
    assert sample.host_ns == 4 and sample.sample_counter == 0 and sample.time_code_ms == 0
    # sample 1 incomplete, overtaken by sample 3: its datagrams are counted, 1 and 2 lost
    d1, d3 = split_pose(1), split_pose(3)
    r.feed(d1[0], 5)
    for d in d3:
        r.feed(d, 6)
    assert r.dropped["incomplete"] == 1 and r.lost_samples == 2
    r.feed(d1[1], 7)  # late: older than the newest complete
    r.feed(split_pose(4, char=1)[0], 8)
    r.feed(b"garbage", 9)
    r.feed(header("25", 9, 0, True, 0, 0, 0, 0), 10)
    assert r.dropped["late"] == 1 and r.dropped["other_character"] == 1 and r.dropped["malformed"] == 1
    assert r.dropped["other_type"] == 1
    assert [g.sample_counter for g in got] == [0, 3] and r.latest("02") is got[-1] and r.latest("20") is None
    joints = {(0x0902, 0x0A01): (1.0, 2.0, 3.0), (0x0802, 0x0901): (4.0, 5.0, 6.0)}
    j = r.feed(joint_datagram(3, joints), 11)
    assert j is not None and j.joints[(0x0802, 0x0901)].tolist() == [4.0, 5.0, 6.0]
    assert r.counters()["received"] == 3


@given(st.lists(st.binary(max_size=120), max_size=30))
def test_receiver_feed_never_raises(datagrams) -> None:
    r = mvn.MvnReceiver()
    for d in datagrams:
        r.feed(d, 0)
        r.feed(b"MXTP02" + d, 0)
    assert r.datagrams == 2 * len(datagrams)


def test_receiver_over_udp_and_bind_error() -> None:
    got = []
    with mvn.MvnReceiver(sink=got.append, port=0) as r:
        host, port = r.address
        assert host == "127.0.0.1" and port > 0
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
            for d in split_pose(42):
                s.sendto(d, (host, port))
            s.sendto(b"\x00" * 30, (host, port))
        deadline = time.monotonic() + 2
        while (len(got) < 1 or r.dropped["malformed"] < 1) and time.monotonic() < deadline:
            time.sleep(0.005)
        assert [g.sample_counter for g in got] == [42] and r.dropped["malformed"] == 1
        with pytest.raises(DeviceError, match="bind"):
            mvn.MvnReceiver(port=port).start()


def test_pose_parts_are_joined_by_sample_counter_and_a_lone_part_is_kept() -> None:
    from daq.devices.mvn import MvnSampleJoiner
    from daq.samples import PoseSample

    joiner = MvnSampleJoiner()
    seg = {1: (np.zeros(3), np.array([1.0, 0, 0, 0]))}
    joints = {(1, 2): np.zeros(3)}
    assert joiner.join(PoseSample(10, 7, 70, segments=seg)) == []
    (both,) = joiner.join(PoseSample(11, 7, 70, joints=joints))
    assert (both.host_ns, both.sample_counter, set(both.segments), set(both.joints)) == (10, 7, {1}, {(1, 2)})
    assert joiner.join(PoseSample(20, 8, 80, segments=seg)) == []
    (lone,) = joiner.join(PoseSample(30, 9, 90, segments=seg))  # sample 8's joints never came
    assert lone.sample_counter == 8 and not lone.joints
    whole = PoseSample(40, 10, 100, segments=seg, joints=joints)
    assert [p.sample_counter for p in joiner.join(whole)] == [9, 10]


def test_a_restart_of_mvn_is_a_new_stream_not_the_end_of_q() -> None:
    """Issue 15 item 1: counter back to 0 (MVN restarted) -> a restart notice, samples accepted again."""
    got, notices = [], []
    r = mvn.MvnReceiver(sink=got.append, on_notice=lambda kind, fields: notices.append((kind, fields)))
    for c in range(1000, 1010):
        r.feed(pose_datagram(c, SEG), c)
    assert r.feed(pose_datagram(1005, SEG), 2000) is None and r.dropped["late"] == 1  # reordering: late
    for c in range(0, 5):  # MVN restarted: its counter starts again at 0
        assert r.feed(pose_datagram(c, SEG), 3000 + c) is not None
    assert [g.sample_counter for g in got][-5:] == [0, 1, 2, 3, 4]
    assert r.restarts == 1 and notices[0][0] == "restart" and notices[0][1]["from_counter"] == 1009
    assert r.lost_samples == 0  # a restart is not counted as lost samples


def test_one_stray_datagram_with_a_huge_counter_does_not_freeze_the_stream() -> None:
    got = []
    r = mvn.MvnReceiver(sink=got.append)
    for c in range(10):
        r.feed(pose_datagram(c, SEG), c)
    r.feed(pose_datagram(3_000_000_000, SEG), 10)  # a stray sample far ahead
    for c in range(10, 20):
        r.feed(pose_datagram(c, SEG), 11 + c)
    assert [g.sample_counter for g in got][-10:] == list(range(10, 20))
    assert r.lost_samples == 0


def test_the_counter_wrap_continues_the_stream() -> None:
    got = []
    r = mvn.MvnReceiver(sink=got.append)
    for i, c in enumerate([2**32 - 2, 2**32 - 1, 0, 2]):
        r.feed(pose_datagram(c, SEG), i)
    assert [g.sample_counter for g in got] == [2**32 - 2, 2**32 - 1, 0, 2]
    assert r.restarts == 0 and r.lost_samples == 1


def test_a_second_source_on_the_port_is_refused_and_counted() -> None:
    got = []
    r = mvn.MvnReceiver(sink=got.append, stale_timeout_s=0.5)
    a, b = ("127.0.0.1", 5000), ("127.0.0.1", 6000)
    r.feed(pose_datagram(1, SEG), 0, a)
    r.feed(pose_datagram(500, SEG), 1, b)  # another MVN on the same port
    r.feed(pose_datagram(2, SEG), 2, a)
    assert [g.sample_counter for g in got] == [1, 2] and r.dropped["other_source"] == 1
    # the first source silent for longer than the stale timeout: the other one takes over
    assert r.feed(pose_datagram(7, SEG), 2 + 10**9, b) is not None and r.counters()["source"] == list(b)


def test_a_stream_refused_for_over_a_second_is_reported_once() -> None:
    notices = []
    r = mvn.MvnReceiver(character_id=0, on_notice=lambda kind, fields: notices.append((kind, fields)))
    for i in range(30):  # every datagram is of another character
        r.feed(pose_datagram(i, SEG, char=3), i * 100_000_000)
    kinds = [k for k, _ in notices]
    assert kinds == ["rejecting"] and notices[0][1]["refused"] == {"other_character": 11}
    r.feed(pose_datagram(99, SEG), 4 * 10**9)
    assert [k for k, _ in notices] == ["rejecting", "accepting"]


def test_overflowing_pending_table_evicting_the_completing_sample_does_not_raise() -> None:
    """Issue 15 item 5 (found by fuzzing): four split samples pending, then a late one-datagram sample."""
    got = []
    r = mvn.MvnReceiver(sink=got.append, max_pending_samples=4)
    r.feed(pose_datagram(0, SEG), 0)
    for c in (5, 6, 7, 8):
        r.feed(split_pose(c)[0], c)
    sample = r.feed(pose_datagram(3, SEG), 9)  # complete in one datagram, older than every pending one
    assert sample is not None and sample.sample_counter == 3 and r.dropped["handler_error"] == 0
    # and with the table full of newer samples, a late first part is the one evicted
    r.feed(split_pose(9)[0], 10)
    assert r.feed(split_pose(4)[0], 11) is None and r.dropped["incomplete"] >= 1


@given(st.lists(st.tuples(st.integers(0, 12), st.integers(0, 2), st.booleans()), max_size=40))
def test_reassembly_of_any_interleaving_never_raises(parts) -> None:
    r = mvn.MvnReceiver(max_pending_samples=4)
    for counter, index, last in parts:
        r.feed(pose_datagram(counter, {1: SEG[1]}, index=index, last=last), 0)
