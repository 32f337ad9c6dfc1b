"""The calibration file: save → load identity, defaults, schema version, one-line errors for bad input."""

from __future__ import annotations

import tomllib
from datetime import UTC, datetime, timedelta, timezone

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from daq.calibration_file import (
    CUFF_SEGMENTS,
    NO_CALIBRATION,
    SCHEMA_VERSION,
    Calibration,
    CuffCalibration,
    load_calibration,
    loads_calibration,
    save_calibration,
)
from daq.errors import CalibrationDataError, CalibrationFileError
from daq.samples import SENSOR_NAMES
from daq.tomlwriter import dumps, join_key

T0 = datetime(2026, 12, 13, 19, 40, 0, 123456, tzinfo=UTC)


def _rot_z(angle: float) -> np.ndarray:
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def full_calibration() -> Calibration:
    cal = NO_CALIBRATION
    for i, sensor in enumerate(SENSOR_NAMES):
        cal = cal.with_gravity(
            sensor,
            0.3 + 0.05 * i,
            [0.001 * i, 0.002, 0.03],
            [0.1 * i, -0.2, 0.3, 0.001, -0.002, 0.003],
            when=T0,
            method="static poses, linear least squares, 12 poses",
            residual=0.05,
            condition_number=8.5,
        )
        segment = "shoulder" if sensor == "clavicle" else sensor
        cal = cal.with_mount(sensor, segment, [0.0, 0.1 * i, 0.04], _rot_z(0.3 * i), when=T0, method="tape")
    cal = cal.with_bias("V1", {s: np.arange(6.0) + i for i, s in enumerate(SENSOR_NAMES)}, when=T0, residual=0.02)
    cal = cal.with_bias(2, {"forearm": [1.0, 1.0, 1.0, 0.0, 0.0, 0.0]}, when=T0 + timedelta(minutes=9))
    return cal


def test_no_calibration_is_zero_mass_zero_bias():
    cal = load_calibration("/nonexistent/calibration.toml", missing_ok=True)
    assert cal == NO_CALIBRATION == Calibration()
    for sensor in SENSOR_NAMES:
        assert cal.cuff_mass_kg(sensor) == 0.0
        assert np.array_equal(cal.cuff_com_m(sensor), np.zeros(3))
        assert np.array_equal(cal.offset(sensor), np.zeros(6))
        assert cal.cuff(sensor) == CuffCalibration(None, None)
    assert cal.bias_for("V1").shape == (3, 6) and not cal.bias_for("V1").any()
    assert not cal.has_bias("V1")
    assert loads_calibration(NO_CALIBRATION.to_toml().encode(), "x") == NO_CALIBRATION


def test_with_bias_and_bias_for():
    cal = full_calibration()
    assert np.array_equal(cal.bias_for("V1"), np.arange(6.0) + np.arange(3.0)[:, None])
    # Variation 2 has only the forearm: the others are zero, in the order asked for.
    assert np.array_equal(cal.bias_for(2, ("forearm", "clavicle")), [[1, 1, 1, 0, 0, 0], [0] * 6])
    assert cal.has_bias("2") and cal.has_bias(2)
    assert cal.variations["V1"]["clavicle"].measured.residual == 0.02
    assert cal.variations["V1"]["clavicle"].measured.when == T0
    # A new capture for one sensor keeps the other sensors' entries of that variation.
    again = cal.with_bias("V1", {"forearm": np.ones(6)}, when=T0, method="stationary mean, 5.0 s")
    assert np.array_equal(again.bias_for("V1")[2], np.ones(6))
    assert np.array_equal(again.bias_for("V1")[:2], cal.bias_for("V1")[:2])
    assert again.variations["V1"]["forearm"].measured.method == "stationary mean, 5.0 s"
    # The original is unchanged and read-only.
    assert np.array_equal(cal.bias_for("V1")[2], np.arange(6.0) + 2)
    with pytest.raises(TypeError):
        cal.variations["V3"] = {}  # type: ignore[index]


def test_gravity_and_mount_values():
    cal = full_calibration()
    assert cal.cuff_mass_kg("upper_arm") == pytest.approx(0.35)
    assert np.allclose(cal.cuff_com_m("forearm"), [0.002, 0.002, 0.03])
    mount = cal.cuff("forearm").mount
    assert mount is not None and mount.segment == "forearm"
    assert np.allclose(np.array(mount.rotation), _rot_z(0.6))
    gravity = cal.cuff("clavicle").gravity
    assert gravity is not None and gravity.measured.condition_number == 8.5


def test_mounts_are_the_body_models():
    from daq.body import SEGMENT_NAMES, SensorMount, UpperBodyModel

    assert set(CUFF_SEGMENTS) == set(SEGMENT_NAMES) - {"pelvis"}
    cal = full_calibration()
    mounts = cal.sensor_mounts()
    assert set(mounts) == set(SENSOR_NAMES)
    assert all(isinstance(m, SensorMount) for m in mounts.values())
    assert mounts["clavicle"].segment == "shoulder"
    assert np.allclose(mounts["forearm"].rotation, _rot_z(0.6))
    assert np.allclose(mounts["upper_arm"].translation, [0.0, 0.1, 0.04])
    # Sensors named otherwise are mapped onto their frames by the lab configuration.
    renamed = NO_CALIBRATION.with_mount("cuff_b", "forearm", np.zeros(3), np.eye(3), when=T0)
    assert set(renamed.sensor_mounts({"cuff_b": "forearm"})) == {"forearm"}
    # The body model takes them as they are.
    model = UpperBodyModel.from_anthropometrics(1.70, 65.0, mounts=mounts)
    assert model.sensor_frames == SENSOR_NAMES


def test_with_now_timestamps_are_utc():
    cal = NO_CALIBRATION.with_bias("V1", {"forearm": np.zeros(6)})
    when = cal.variations["V1"]["forearm"].measured.when
    assert when.tzinfo is not None and when.utcoffset() == timedelta(0)
    assert abs(datetime.now(UTC) - when) < timedelta(minutes=1)
    local = datetime(2026, 1, 1, 12, tzinfo=timezone(timedelta(hours=2)))
    cal = NO_CALIBRATION.with_bias("V1", {"forearm": np.zeros(6)}, when=local)
    assert cal.variations["V1"]["forearm"].measured.when == local
    assert cal.variations["V1"]["forearm"].measured.when.utcoffset() == timedelta(0)


@pytest.mark.parametrize(
    "call",
    [
        lambda c: c.with_bias("V1", {"forearm": np.zeros(5)}),
        lambda c: c.with_bias("V1", {"forearm": [0, 0, 0, 0, 0, np.nan]}),
        lambda c: c.with_bias("V1", {"fore arm": np.zeros(6)}),
        lambda c: c.with_bias("", {"forearm": np.zeros(6)}),
        lambda c: c.with_bias("V1", {"forearm": np.zeros(6)}, when=datetime(2026, 1, 1)),
        lambda c: c.with_bias("V1", {"forearm": np.zeros(6)}, residual=-1.0),
        lambda c: c.with_gravity("forearm", -0.1, np.zeros(3), np.zeros(6)),
        lambda c: c.with_gravity("forearm", 0.1, np.zeros(3), np.zeros(6), condition_number=0.5),
        lambda c: c.with_mount("forearm", "forearm", np.zeros(3), 2 * np.eye(3)),
        lambda c: c.with_mount("forearm", "forearm", np.zeros(3), np.diag([1.0, 1.0, -1.0])),
        lambda c: c.with_mount("forearm", "wrist", np.zeros(3), np.eye(3)),
    ],
)
def test_bad_python_inputs_are_calibration_errors(call):
    with pytest.raises(CalibrationDataError):
        call(NO_CALIBRATION)


# ---------------------------------------------------------------- save / load


def test_save_load_identity(tmp_path):
    cal = full_calibration()
    path = tmp_path / "cal.toml"
    save_calibration(cal, path)
    assert load_calibration(path) == cal
    assert tomllib.loads(path.read_text())["schema_version"] == SCHEMA_VERSION
    # Overwriting replaces the file and leaves no temporary file behind.
    smaller = NO_CALIBRATION.with_bias("V9", {"clavicle": np.ones(6)}, when=T0)
    save_calibration(smaller, str(path))
    assert load_calibration(str(path)) == smaller
    assert sorted(p.name for p in tmp_path.iterdir()) == ["cal.toml"]


def test_save_failure_is_one_line_and_leaves_nothing(tmp_path):
    target = tmp_path / "is_a_dir"
    target.mkdir()
    with pytest.raises(CalibrationFileError) as info:
        save_calibration(full_calibration(), target)
    assert "\n" not in str(info.value) and str(target) in str(info.value)
    assert [p.name for p in tmp_path.iterdir()] == ["is_a_dir"] and not any(target.iterdir())
    with pytest.raises(CalibrationFileError, match="its directory .*missing does not exist"):
        save_calibration(full_calibration(), tmp_path / "missing" / "cal.toml")


GOLDEN_TOML = """\
# rhhi calibration file; written by rhhi calibrate (see daq/calibration_file.py)
schema_version = 1

[cuffs.forearm.gravity]
mass_kg = 0.41
com_m = [0.0, 0.004, 0.031]
offset = [0.2, -0.1, 0.4, 0.001, 0.0, -0.002]
measured_at = 2026-12-13T19:40:00.123456+00:00
method = "static poses, 12 poses"
residual = 0.08
condition_number = 9.3

[cuffs.forearm.mount]
segment = "forearm"
translation_m = [0.0, 0.15, 0.04]
rotation = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]
measured_at = 2026-12-13T19:00:00+00:00
method = "tape measure"

[variations."V 1".cuff-b]
bias = [1.2, -0.4, 3.1, 0.02, 0.0, 1e-17]
measured_at = 2026-12-13T19:40:00.123456+00:00
method = "mean, \\"5 s\\""
residual = 0.05
"""


def test_written_bytes_are_pinned(tmp_path):
    # The exact text save_calibration writes: sessions record it, and diffs of calibration files stay readable.
    cal = NO_CALIBRATION.with_gravity(
        "forearm",
        0.41,
        [0.0, 0.004, 0.031],
        [0.2, -0.1, 0.4, 0.001, 0.0, -0.002],
        when=T0,
        method="static poses, 12 poses",
        residual=0.08,
        condition_number=9.3,
    )
    cal = cal.with_mount(
        "forearm",
        "forearm",
        [0.0, 0.15, 0.04],
        np.eye(3),
        when=datetime(2026, 12, 13, 20, 0, tzinfo=timezone(timedelta(hours=1))),
        method="tape measure",
    )
    cal = cal.with_bias(
        "V 1", {"cuff-b": [1.2, -0.4, 3.1, 0.02, 0.0, 1e-17]}, when=T0, method='mean, "5 s"', residual=0.05
    )
    path = tmp_path / "cal.toml"
    save_calibration(cal, path)
    assert path.read_bytes() == GOLDEN_TOML.encode("utf-8")
    assert loads_calibration(GOLDEN_TOML.encode(), "golden") == cal
    assert NO_CALIBRATION.to_toml() == (
        "# rhhi calibration file; written by rhhi calibrate (see daq/calibration_file.py)\n"
        "schema_version = 1\n\n[cuffs]\n\n[variations]\n"
    )


finite = st.floats(min_value=-1e6, max_value=1e6, allow_nan=False)
names = st.from_regex(r"[A-Za-z0-9_-]{1,8}", fullmatch=True)
whens = st.datetimes(min_value=datetime(1971, 1, 1), max_value=datetime(2200, 1, 1), timezones=st.just(UTC))
methods = st.text(min_size=1, max_size=30)
optional_nonneg = st.one_of(st.none(), st.floats(min_value=0.0, max_value=1e9))


@st.composite
def calibrations(draw) -> Calibration:
    cal = NO_CALIBRATION
    for sensor in draw(st.lists(names, max_size=3, unique=True)):
        if draw(st.booleans()):
            cal = cal.with_gravity(
                sensor,
                draw(st.floats(0.0, 20.0)),
                draw(st.lists(st.floats(-0.5, 0.5), min_size=3, max_size=3)),
                draw(st.lists(finite, min_size=6, max_size=6)),
                when=draw(whens),
                method=draw(methods),
                residual=draw(optional_nonneg),
                condition_number=draw(st.one_of(st.none(), st.floats(1.0, 1e12))),
            )
        if draw(st.booleans()):
            q = np.array(draw(st.lists(st.floats(-1, 1), min_size=4, max_size=4)))
            if np.linalg.norm(q) < 0.1:
                q = np.array([1.0, 0.0, 0.0, 0.0])
            w, x, y, z = q / np.linalg.norm(q)
            rot = np.array(
                [
                    [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
                    [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
                    [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
                ]
            )
            cal = cal.with_mount(
                sensor,
                draw(st.sampled_from(CUFF_SEGMENTS)),
                draw(st.lists(st.floats(-2, 2), min_size=3, max_size=3)),
                rot,
                when=draw(whens),
                method=draw(methods),
            )
    variation_names = st.text(min_size=1, max_size=10).filter(lambda s: s.strip() and s.isprintable())
    for variation in draw(st.lists(variation_names, max_size=3, unique=True)):
        biases = draw(st.dictionaries(names, st.lists(finite, min_size=6, max_size=6), min_size=1, max_size=3))
        cal = cal.with_bias(variation, biases, when=draw(whens), residual=draw(optional_nonneg))
    return cal


@settings(max_examples=100, suppress_health_check=[HealthCheck.too_slow])
@given(cal=calibrations())
def test_save_load_identity_generated(tmp_path_factory, cal):
    path = tmp_path_factory.mktemp("cal") / "calibration.toml"
    save_calibration(cal, path)
    assert load_calibration(path) == cal
    assert loads_calibration(cal.to_toml().encode(), "mem") == cal


# ---------------------------------------------------------------- bad files


def _mapping():
    return tomllib.loads(full_calibration().to_toml())


def _error(data, source="cal.toml") -> str:
    with pytest.raises(CalibrationFileError) as info:
        Calibration.from_mapping(data, source)
    text = str(info.value)
    assert "\n" not in text and text.startswith(f"{source}: ")
    return text


@pytest.mark.parametrize(("version", "word"), [(0, "older"), (SCHEMA_VERSION + 1, "newer"), (-5, "older")])
def test_out_of_date_schema_version(version, word):
    data = _mapping()
    data["schema_version"] = version
    text = _error(data)
    assert "schema_version" in text and word in text and f"got {version}" in text


@pytest.mark.parametrize("value", ["1", 1.0, True, None])
def test_schema_version_must_be_the_integer(value):
    data = _mapping()
    if value is None:
        del data["schema_version"]
    else:
        data["schema_version"] = value
    assert "cal.toml: schema_version: expected" in _error(data)


def _set(data, path, value):
    for part in path[:-1]:
        data = data[part]
    data[path[-1]] = value


FW = ("cuffs", "forearm")


@pytest.mark.parametrize(
    ("path", "value", "key"),
    [
        ((*FW, "gravity", "mass_kg"), -0.2, "cuffs.forearm.gravity.mass_kg"),
        ((*FW, "gravity", "mass_kg"), "0.4", "cuffs.forearm.gravity.mass_kg"),
        ((*FW, "gravity", "com_m"), [0.0, 0.0], "cuffs.forearm.gravity.com_m"),
        ((*FW, "gravity", "com_m"), [0.0, 5.0, 0.0], "cuffs.forearm.gravity.com_m"),
        ((*FW, "gravity", "offset"), [0, 0, "x", 0, 0, 0], "cuffs.forearm.gravity.offset[2]"),
        ((*FW, "gravity", "measured_at"), datetime(2026, 1, 1), "cuffs.forearm.gravity.measured_at"),
        ((*FW, "gravity", "measured_at"), "yesterday", "cuffs.forearm.gravity.measured_at"),
        ((*FW, "gravity", "method"), "", "cuffs.forearm.gravity.method"),
        ((*FW, "gravity", "residual"), -1.0, "cuffs.forearm.gravity.residual"),
        ((*FW, "gravity", "condition_number"), 0.5, "cuffs.forearm.gravity.condition_number"),
        ((*FW, "gravity", "mass"), 0.5, "cuffs.forearm.gravity.mass"),
        ((*FW, "mount", "segment"), "clavicle", "cuffs.forearm.mount.segment"),
        ((*FW, "mount", "segment"), "pelvis", "cuffs.forearm.mount.segment"),
        ((*FW, "mount", "rotation"), [[1, 0, 0], [0, 1, 0], [0, 0, -1]], "cuffs.forearm.mount.rotation"),
        ((*FW, "mount", "rotation"), [[1, 0, 0], [0, 1, 0]], "cuffs.forearm.mount.rotation"),
        ((*FW, "mount", "rotation"), [[1, 0, 0], [0, 1, 0], [0, 0]], "cuffs.forearm.mount.rotation[2]"),
        ((*FW, "mount", "translation_m"), [0, 0, float("inf")], "cuffs.forearm.mount.translation_m[2]"),
        ((*FW, "mount", "quaternion"), [1, 0, 0, 0], "cuffs.forearm.mount.quaternion"),
        ((*FW, "weight"), {}, "cuffs.forearm.weight"),
        (("cuffs", "fore arm"), {}, 'cuffs."fore arm"'),
        (("cuffs", "forearm"), 3, "cuffs.forearm"),
        (("variations", "V1", "forearm", "bias"), [0.0] * 5, "variations.V1.forearm.bias"),
        (("variations", "V1", "forearm", "measured_at"), 5, "variations.V1.forearm.measured_at"),
        (("variations", "V1", "upper_arm", "bais"), [0.0] * 6, "variations.V1.upper_arm.bais"),
        (("variations", "V1", "forearm"), [1, 2], "variations.V1.forearm"),
        (("variations", "V 2"), {"forearm": {}}, 'variations."V 2".forearm.bias'),
        (("variations", ""), {}, 'variations.""'),
        (("cuff",), {}, "cuff"),
    ],
)
def test_malformed_field_is_named(path, value, key):
    data = _mapping()
    _set(data, path, value)
    text = _error(data)
    assert text.startswith(f"cal.toml: {key}: expected "), text


def _leaf_paths(value, path=()):
    if isinstance(value, dict):
        for name, item in value.items():
            yield from _leaf_paths(item, (*path, name))
    else:
        yield path


LEAVES = list(_leaf_paths(_mapping()))

toml_values = st.recursive(
    st.one_of(
        st.booleans(),
        st.integers(min_value=-(2**63), max_value=2**63 - 1),
        st.floats(),
        st.text(max_size=12),
        st.datetimes(timezones=st.one_of(st.none(), st.just(UTC))),
        st.dates(),
    ),
    lambda inner: st.one_of(st.lists(inner, max_size=4), st.dictionaries(st.text(max_size=6), inner, max_size=3)),
    max_leaves=8,
)


def _valid_or_one_line(data, source="cal.toml"):
    try:
        cal = Calibration.from_mapping(data, source)
    except CalibrationFileError as exc:
        assert "\n" not in str(exc) and str(exc).startswith(f"{source}: ")
        return str(exc)
    assert isinstance(cal, Calibration)
    return None


@settings(max_examples=300, suppress_health_check=[HealthCheck.too_slow])
@given(path=st.sampled_from(LEAVES), value=toml_values)
def test_any_value_at_any_field_is_valid_or_one_line_error(path, value):
    data = _mapping()
    _set(data, path, value)
    _valid_or_one_line(data)


@settings(max_examples=150)
@given(
    where=st.sampled_from([(), (*FW, "gravity"), (*FW, "mount"), ("variations", "V1", "clavicle")]),
    name=st.text(min_size=1, max_size=10),
    value=toml_values,
)
def test_unknown_fields_are_errors(where, name, value):
    data = _mapping()
    table = data
    for part in where:
        table = table[part]
    if name in table:
        return
    table[name] = value
    assert _valid_or_one_line(data) is not None


@settings(max_examples=200)
@given(raw=st.one_of(st.binary(max_size=300), st.text(max_size=300).map(str.encode)))
def test_arbitrary_bytes_as_the_file(tmp_path_factory, raw):
    path = tmp_path_factory.mktemp("cal") / "calibration.toml"
    path.write_bytes(raw)
    try:
        cal = load_calibration(path)
    except CalibrationFileError as exc:
        assert "\n" not in str(exc) and str(exc).startswith(f"{path}: ")
    else:
        assert isinstance(cal, Calibration)


@settings(max_examples=200)
@given(raw=st.one_of(st.binary(max_size=300), st.text(max_size=300).map(str.encode)))
def test_arbitrary_bytes_as_an_attachment(raw):
    try:
        cal = loads_calibration(raw, "session.mcap:calibration.toml")
    except CalibrationFileError as exc:
        assert "\n" not in str(exc) and str(exc).startswith("session.mcap:calibration.toml: ")
    else:
        assert isinstance(cal, Calibration)


@settings(max_examples=200, suppress_health_check=[HealthCheck.too_slow])
@given(st.dictionaries(st.text(max_size=10), toml_values, max_size=4))
def test_arbitrary_documents_of_this_version_are_valid_or_one_line_error(data):
    _valid_or_one_line({**data, "schema_version": SCHEMA_VERSION})


sensor_keys = st.one_of(names, st.text(max_size=8))


@settings(max_examples=200, suppress_health_check=[HealthCheck.too_slow])
@given(
    table=st.sampled_from(["cuffs", "variations"]),
    good=st.lists(names, max_size=3, unique=True),
    bad_name=sensor_keys,
    bad_value=toml_values,
    position=st.integers(0, 3),
)
def test_the_error_names_the_bad_entry_of_a_table_keyed_by_name(table, good, bad_name, bad_value, position):
    # msgspec's own path says only "[...]" inside such a table; the error must still name the entry.
    entry = (
        {"gravity": {"mass_kg": 0.4, "com_m": [0, 0, 0.03], "offset": [0] * 6, "measured_at": T0, "method": "m"}}
        if table == "cuffs"
        else {"forearm": {"bias": [0] * 6, "measured_at": T0, "method": "m"}}
    )
    if bad_name in good:
        return
    entries = [(name, entry) for name in good]
    entries.insert(min(position, len(entries)), (bad_name, bad_value))
    data = {"schema_version": SCHEMA_VERSION, table: dict(entries)}
    text = _valid_or_one_line(data)
    if text is not None:
        bad_key = join_key(table, bad_name)
        assert text.startswith((f"cal.toml: {bad_key}: ", f"cal.toml: {bad_key}.", f"cal.toml: {bad_key}[")), text


def test_a_hand_written_file_with_iso_strings_loads(tmp_path):
    path = tmp_path / "cal.toml"
    text = dumps(
        {
            "schema_version": SCHEMA_VERSION,
            "variations": {
                "V1": {
                    "forearm": {
                        "bias": [0, 0, 1, 0, 0, 0],
                        "measured_at": "2026-12-13T20:00:00+01:00",
                        "method": "stationary mean, 5.0 s",
                    }
                }
            },
        }
    )
    path.write_text(text)
    cal = load_calibration(path)
    assert cal.variations["V1"]["forearm"].measured.when == datetime(2026, 12, 13, 19, 0, tzinfo=UTC)
    assert np.array_equal(cal.bias_for("V1")[2], [0, 0, 1, 0, 0, 0])


def test_missing_file_without_missing_ok(tmp_path):
    with pytest.raises(CalibrationFileError, match=r"absent\.toml: <file>: expected an existing file"):
        load_calibration(tmp_path / "absent.toml")


def test_the_documented_example_loads():
    import textwrap

    import daq.calibration_file as store

    example = textwrap.dedent(store.__doc__.split("::", 1)[1].split("Cuffs are keyed", 1)[0])
    cal = Calibration.from_mapping(tomllib.loads(example), "daq/calibration_file.py docstring")
    assert cal.cuff_mass_kg("forearm") == 0.41
    assert cal.cuff("forearm").mount.segment == "forearm"
    assert np.allclose(cal.bias_for("V1")[2], [1.2, -0.4, 3.1, 0.02, 0.0, 0.01])


def test_entries_for_sensors_the_lab_does_not_have_are_refused(tmp_path) -> None:
    """Issue 15 item 4: a misspelt cuff name used to mean silently no compensation."""
    from daq.calibration_file import NO_CALIBRATION, load_calibration, save_calibration
    from daq.config import load_config
    from daq.daemon import Daemon

    config = load_config()
    names = [s.name for s in config.sensors]
    good = NO_CALIBRATION.with_gravity(names[0], 0.4, [0.0, 0.0, 0.03], [0.0] * 6)
    good.check_sensors(names, "cal.toml")  # known sensors pass
    path = tmp_path / "cal.toml"
    save_calibration(good.with_gravity("forarm", 0.4, [0.0, 0.0, 0.03], [0.0] * 6), path)
    cal = load_calibration(path)
    with pytest.raises(CalibrationFileError, match=r"cal.toml: cuffs.forarm: expected a sensor of the lab"):
        cal.check_sensors(names, str(path))
    with pytest.raises(CalibrationFileError, match="cuffs.forarm"):
        Daemon(config, cal, tmp_path, calibration_path=path)
    biased = good.with_bias("V1", {"upperarm": np.zeros(6)})
    with pytest.raises(CalibrationFileError, match=r"variations.V1.upperarm"):
        biased.check_sensors(names, "cal.toml")


@pytest.mark.parametrize("depth", [40, 5000])
def test_deeply_nested_toml_is_one_line_not_a_recursion_error(tmp_path, depth: int) -> None:
    """Issue 15 item 11: RecursionError from tomllib (or from the checks after it) escaped as a traceback."""
    from daq.calibration_file import load_calibration
    from daq.config import load_config
    from daq.errors import ConfigError

    path = tmp_path / "deep.toml"
    path.write_text("schema_version = 1\nx = " + "[" * depth + "]" * depth + "\n")
    with pytest.raises(CalibrationFileError, match="TOML nested at most 32 levels deep"):
        load_calibration(path)
    with pytest.raises(ConfigError, match="TOML nested at most 32 levels deep"):
        load_config(path)
