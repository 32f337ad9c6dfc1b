"""Xbus codec against the five real MTi captures, plus property tests on arbitrary bytes."""

from __future__ import annotations

import os
import random
import struct
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from daq.devices import xbus_codec
from daq.errors import XbusFormatError


def _find_fixtures() -> Path:
    """The real Xbus captures: $RHHI_XBUS_FIXTURES, or shared/ beside the repository (as CI lays it out)."""
    repo = Path(__file__).resolve().parents[3]
    candidates = [
        os.environ.get("RHHI_XBUS_FIXTURES"),
        repo.parent / "shared" / "fixtures" / "xbus",
        Path("/work/shared/fixtures/xbus"),
    ]
    for candidate in candidates:
        if candidate and Path(candidate).is_dir():
            return Path(candidate)
    return repo.parent / "shared" / "fixtures" / "xbus"


FIXTURES = _find_fixtures()
CAPTURES = [f"mti-{i}" for i in range(1, 6)]
# the Go library that wrote the golden files spells a few names differently from Xsens
GOLDEN_NAMES = {
    "UTCTime": "UtcTime",
    "PositionECEF": "PositionEcef",
    "GNSSPVTData": "GnssPvtData",
    "GNSSSatInfo": "GnssSatInfo",
}

if not FIXTURES.is_dir() and os.environ.get("CI"):
    # in CI the ground truth must be there: a silent skip would hide a broken parser
    raise RuntimeError(f"Xbus fixtures not found at {FIXTURES} (set RHHI_XBUS_FIXTURES)")
pytestmark = pytest.mark.skipif(not FIXTURES.is_dir(), reason=f"Xbus fixtures not found at {FIXTURES}")


def golden_blocks(path: Path) -> list[list[tuple[str, list[str]]]]:
    """output.golden -> per message, the ordered list of (header, value lines)."""
    blocks: list[list[tuple[str, list[str]]]] = []
    current: list[tuple[str, list[str]]] = []
    for line in path.read_text().splitlines():
        if not line.strip():
            if current:
                blocks.append(current)
                current = []
        elif line.startswith("  "):
            current[-1][1].append(line.strip())
        else:
            current.append((line.rstrip(":"), []))
    if current:
        blocks.append(current)
    return blocks


def split_header(header: str) -> tuple[str, str | None, str | None]:
    if "(" not in header:
        return GOLDEN_NAMES.get(header, header), None, None
    name, inner = header[:-1].split("(")
    parts = inner.split(",")
    frame, fmt = (parts[0], parts[1]) if len(parts) == 2 else (None, parts[0])
    return GOLDEN_NAMES.get(name, name), frame, fmt


def check_value(packet: xbus_codec.MtPacket, lines: list[str]) -> None:
    name, value = packet.name, packet.value
    if name in ("StatusWord", "StatusByte"):
        width = 32 if name == "StatusWord" else 8
        assert format(value, f"0{width}b") == lines[0]
    elif name == "UtcTime":
        assert value.isoformat() == lines[0]
    elif name in ("GnssPvtData", "GnssSatInfo"):
        for line in lines:
            key, text = line.split(":")
            assert value[key] == int(text), (name, key)
    elif isinstance(value, int):
        assert value == int(lines[0])
    elif isinstance(value, float):
        assert value == float(lines[0])
    else:
        expected = [float(line.split(":")[1]) for line in lines]
        flat = value.T.ravel() if name == "RotationMatrix" else value.ravel()  # golden lists a..i as sent
        assert flat.tolist() == expected, name


def load(capture: str) -> tuple[bytes, list[str]]:
    raw = (FIXTURES / capture / "output.bin").read_bytes()
    framed = (FIXTURES / capture / "messages.golden").read_text().split()
    return raw, framed


@pytest.mark.parametrize("capture", CAPTURES)
def test_framing_matches_messages_golden(capture: str) -> None:
    raw, framed = load(capture)
    parser = xbus_codec.XbusParser()
    messages = parser.feed(raw)
    assert [m.raw.hex() for m in messages] == framed
    assert all(m.mid == xbus_codec.MID_MTDATA2 and m.bid == xbus_codec.BID_MASTER for m in messages)
    assert parser.skipped_bytes == 0 and parser.bad_checksums == 0 and parser.pending == 0
    # the frames rebuild byte for byte from (mid, data, bid)
    assert [xbus_codec.build_message(m.mid, m.data, m.bid).hex() for m in messages] == framed


@pytest.mark.parametrize("capture", CAPTURES)
def test_every_value_matches_output_golden(capture: str) -> None:
    raw, _ = load(capture)
    messages = xbus_codec.XbusParser().feed(raw)
    blocks = golden_blocks(FIXTURES / capture / "output.golden")
    assert len(blocks) == len(messages)
    checked = 0
    for message, block in zip(messages, blocks, strict=True):
        packets = xbus_codec.decode_mtdata2_packets(message.data)
        assert [p.name for p in packets] == [split_header(h)[0] for h, _ in block]
        for packet, (header, lines) in zip(packets, block, strict=True):
            _, frame, fmt = split_header(header)
            assert packet.number_format == fmt and packet.frame == frame, header
            check_value(packet, lines)
            checked += 1
        as_dict = xbus_codec.decode_mtdata2(message.data)
        assert list(as_dict) == [p.name for p in packets]
    assert checked > 1000


@pytest.mark.parametrize("capture", CAPTURES)
def test_byte_at_a_time_and_garbage_between_messages(capture: str) -> None:
    raw, framed = load(capture)
    rng = random.Random(capture)
    stream = bytearray()
    garbage_total = 0
    for hexmsg in framed:
        # garbage that contains a preamble now and then, but never a valid frame
        garbage = bytes(rng.choice([0x00, 0x55, 0xFA, 0x12, 0xFF, 0x36]) for _ in range(rng.randint(0, 7)))
        stream += garbage
        garbage_total += len(garbage)
        stream += bytes.fromhex(hexmsg)
    parser = xbus_codec.XbusParser(bids={xbus_codec.BID_MASTER})
    got = []
    for b in stream:
        got.extend(parser.feed(bytes((b,))))
    # a dangling 0xFA at the very end could still be waiting; everything else is framed
    assert [m.raw.hex() for m in got] == framed
    assert parser.skipped_bytes + parser.pending == garbage_total
    # and in random chunks
    parser = xbus_codec.XbusParser(bids={xbus_codec.BID_MASTER})
    got, pos = [], 0
    while pos < len(stream):
        step = rng.randint(1, 300)
        got.extend(parser.feed(bytes(stream[pos : pos + step])))
        pos += step
    assert [m.raw.hex() for m in got] == framed


def test_bad_checksum_is_counted_and_next_message_kept() -> None:
    raw, framed = load("mti-5")
    first, second = bytes.fromhex(framed[0]), bytes.fromhex(framed[1])
    corrupted = first[:-1] + bytes(((first[-1] + 1) & 0xFF,))
    parser = xbus_codec.XbusParser()
    got = parser.feed(corrupted + second)
    assert [m.raw for m in got] == [second]
    assert parser.bad_checksums >= 1
    assert parser.skipped_bytes == len(corrupted)


@pytest.mark.parametrize("capture", CAPTURES)
def test_outputconfig_exchange(capture: str) -> None:
    payload = (FIXTURES / capture / "outputconfig.bin").read_bytes()
    entries = xbus_codec.decode_output_configuration(payload)
    golden = golden_blocks(FIXTURES / capture / "outputconfig.golden")[0]
    assert len(entries) == len(golden)
    for (xdi, rate), (header, lines) in zip(entries, golden, strict=True):
        name, frame, fmt = split_header(header)
        assert lines[0] == ("Max" if rate == xbus_codec.RATE_MAX else f"{rate} Hz")
        if name in xbus_codec.KIND_NAMES.values():
            assert xbus_codec.KIND_NAMES[xdi & xbus_codec.KIND_MASK] == name
        if fmt is not None:
            assert xbus_codec.FORMAT_NAMES[xdi & xbus_codec.FORMAT_MASK] == fmt
        if frame is not None:
            assert xbus_codec.FRAME_NAMES[xdi & xbus_codec.FRAME_MASK] == frame
    assert xbus_codec.encode_output_configuration(entries) == payload
    # as it travels: a SetOutputConfiguration message and its ack
    message = xbus_codec.build_message(xbus_codec.MID_SET_OUTPUT_CONFIGURATION, payload)
    (parsed,) = xbus_codec.XbusParser().feed(message)
    assert decode_check(parsed) == entries


def decode_check(message: xbus_codec.XbusMessage) -> list[tuple[int, int]]:
    assert message.mid == xbus_codec.MID_SET_OUTPUT_CONFIGURATION
    return xbus_codec.decode_output_configuration(message.data)


def test_protocol_test_vectors() -> None:
    assert xbus_codec.build_message(xbus_codec.MID_REQ_DID).hex() == "faff000001"
    assert xbus_codec.build_message(xbus_codec.MID_GOTO_CONFIG).hex() == "faff3000d1"
    assert xbus_codec.build_message(xbus_codec.MID_GOTO_MEASUREMENT).hex() == "faff1000f1"
    assert xbus_codec.build_message(xbus_codec.MID_WAKEUP).hex() == "faff3e00c3"
    assert xbus_codec.build_message(xbus_codec.MID_WAKEUP_ACK).hex() == "faff3f00c2"


def test_fixed_16_32_examples_from_protocol_doc() -> None:
    data = struct.pack(">HB", 0x4022, 18) + bytes.fromhex("ADF0529800 39".replace(" ", "")) * 0
    vals = xbus_codec._decode_reals(bytes.fromhex("ADF052980039F63FCAF0FFFF"), 2, 2)
    assert vals == [57.67944828234613, -0.038089100271463394]
    assert data  # packet header packs


def test_extended_length_round_trip() -> None:
    data = bytes(range(256)) * 2
    frame = xbus_codec.build_message(0x36, data)
    assert frame[3] == 0xFF and (frame[4] << 8 | frame[5]) == 512
    (msg,) = xbus_codec.XbusParser().feed(frame)
    assert msg.data == data


def test_unknown_xdi_skipped_by_size_and_wrong_size_rejected() -> None:
    payload = struct.pack(">HB", 0x9990, 5) + b"12345" + struct.pack(">HBH", 0x1020, 2, 77)
    assert xbus_codec.decode_mtdata2(payload) == {"PacketCounter": 77}
    with pytest.raises(XbusFormatError, match="PacketCounter"):
        xbus_codec.decode_mtdata2(struct.pack(">HBI", 0x1020, 4, 77))
    with pytest.raises(XbusFormatError, match="announces"):
        xbus_codec.decode_mtdata2(struct.pack(">HB", 0x2010, 16) + b"\0" * 3)


@given(st.binary(max_size=600))
def test_parser_never_raises_on_arbitrary_bytes(data: bytes) -> None:
    parser = xbus_codec.XbusParser()
    messages = parser.feed(data)
    for m in messages:
        assert xbus_codec.build_message(m.mid, m.data, m.bid) == m.raw or m.raw[3] == 0xFF
    assert parser.skipped_bytes + parser.pending + sum(len(m.raw) for m in messages) == len(data)


@given(st.binary(max_size=300))
def test_mtdata2_decoder_only_raises_its_own_error(data: bytes) -> None:
    try:
        xbus_codec.decode_mtdata2(data)
    except XbusFormatError:
        pass


_FLOAT_XDIS = [(kind | fmt, count) for kind, (_, count, _) in xbus_codec._FLOAT_KINDS.items() for fmt in range(4)]


@given(
    st.lists(st.sampled_from(_FLOAT_XDIS), min_size=1, max_size=6, unique_by=lambda t: t[0] & xbus_codec.KIND_MASK),
    st.integers(0, 0xFF),
    st.data(),
)
def test_valid_mtdata2_survives_encode_decode(xdis, bid, data) -> None:
    payload = bytearray()
    expected = {}
    for xdi, count in xdis:
        fmt = xdi & 3
        if fmt == 0:
            vals = data.draw(st.lists(st.floats(width=32, allow_nan=False), min_size=count, max_size=count))
            body = struct.pack(f">{count}f", *vals)
        elif fmt == 3:
            vals = data.draw(st.lists(st.floats(allow_nan=False), min_size=count, max_size=count))
            body = struct.pack(f">{count}d", *vals)
        elif fmt == 1:
            ints = data.draw(st.lists(st.integers(-(2**31), 2**31 - 1), min_size=count, max_size=count))
            body = struct.pack(f">{count}i", *ints)
            vals = [i / 2**20 for i in ints]
        else:
            ints = data.draw(st.lists(st.integers(-(2**47), 2**47 - 1), min_size=count, max_size=count))
            body = b"".join(struct.pack(">Ih", i & 0xFFFFFFFF, i >> 32) for i in ints)
            vals = [i / 2**32 for i in ints]
        payload += struct.pack(">HB", xdi, len(body)) + body
        expected[xbus_codec._FLOAT_KINDS[xdi & xbus_codec.KIND_MASK][0]] = vals
    counter = data.draw(st.integers(0, 0xFFFF))
    payload += struct.pack(">HBH", xbus_codec.XDI_PACKET_COUNTER, 2, counter)
    frame = xbus_codec.build_message(xbus_codec.MID_MTDATA2, bytes(payload), bid)
    (msg,) = xbus_codec.XbusParser().feed(b"\x00\x55" + frame)
    assert msg.bid == bid
    decoded = xbus_codec.decode_mtdata2(msg.data)
    assert decoded["PacketCounter"] == counter
    for name, vals in expected.items():
        got = decoded[name]
        flat = np.asarray(got).T.ravel() if name == "RotationMatrix" else np.atleast_1d(got)
        assert flat.tolist() == vals
