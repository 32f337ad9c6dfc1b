"""The calibration file: cuff masses, centres of mass, offsets, mount poses and per-variation biases.

A TOML file, read by the daemon and recorded in every session::

    schema_version = 1

    [cuffs.forearm.gravity]          # identified by `rhhi calibrate gravity`
    mass_kg = 0.41
    com_m = [0.0, 0.004, 0.031]      # centre of mass in the sensor frame (m)
    offset = [0.2, -0.1, 0.4, 0.001, 0.0, -0.002]   # F/T offsets, N and N·m
    measured_at = 2026-12-13T19:40:00Z
    method = "static poses, linear least squares, 12 poses"
    residual = 0.08                  # optional: RMS residual (N / N·m)
    condition_number = 9.3           # optional

    [cuffs.forearm.mount]            # pose of the sensor on its body segment
    segment = "forearm"              # a daq.body segment: trunk, shoulder, upper_arm, forearm, hand
    translation_m = [0.0, 0.15, 0.04]        # segment origin -> sensor origin, segment frame
    rotation = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]
    measured_at = 2026-12-13T19:00:00Z
    method = "tape measure"

    [variations.V1.forearm]          # captured by `rhhi calibrate bias` before variation V1
    bias = [1.2, -0.4, 3.1, 0.02, 0.0, 0.01]     # N and N·m, sensor frame
    measured_at = 2026-12-13T19:45:00Z
    method = "stationary mean, 5.0 s"
    residual = 0.05                  # optional: the largest per-axis standard deviation

Cuffs are keyed by sensor name (as in the lab configuration). The mount
rotation is a 3×3 rotation matrix segment←sensor (its columns are the
sensor axes in segment coordinates) — a matrix rather than a quaternion, so
that it reads the same as `daq.body.SensorMount.rotation`; it must be
orthonormal with determinant +1 (to 1e-6). `MountPose.to_sensor_mount()` gives the
`daq.body.SensorMount`. Each measured value carries when
(UTC) and how (method, optional residual and condition number) it was
measured. A file of another schema_version, or any malformed field, is a
`CalibrationFileError` naming the field.
"""

from __future__ import annotations

import re
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, replace
from datetime import UTC, datetime
from pathlib import Path
from types import MappingProxyType
from typing import TYPE_CHECKING, Annotated, Any, Literal, cast, overload

import numpy as np
from msgspec import Meta

from daq.body import SEGMENT_NAMES
from daq.body.joints import CuffSegment
from daq.config_fields import FiniteFloat, number, text, to_document
from daq.errors import CalibrationDataError, CalibrationFileError, OutputError
from daq.samples import SENSOR_NAMES
from daq.tomlcheck import DATETIME_WHAT, Checker, Refused, decode, parse_toml, read_toml
from daq.tomlwriter import dumps, join_key

if TYPE_CHECKING:
    from daq.body import SensorMount

SCHEMA_VERSION = 1
_NAME_PATTERN = r"[A-Za-z0-9_-]+"
_ROTATION_TOLERANCE = 1e-6
_MAX_CUFF_MASS_KG = 20.0
_MAX_COM_M = 1.0
CUFF_SEGMENTS: tuple[str, ...] = SEGMENT_NAMES[1:]  # as daq.body.SensorMount accepts

SensorName = Annotated[str, text("a sensor name of letters, digits, '_' or '-'", pattern=rf"\A{_NAME_PATTERN}\Z")]
Vector3 = tuple[FiniteFloat, FiniteFloat, FiniteFloat]
Vector6 = tuple[FiniteFloat, FiniteFloat, FiniteFloat, FiniteFloat, FiniteFloat, FiniteFloat]


def _file_error(source: str, key: str, expected: str, got: object = None) -> CalibrationFileError:
    got_text = "" if got is None else f", got {got!r}"
    return CalibrationFileError(f"{source}: {key}: expected {expected}{got_text}")


@dataclass(frozen=True)
class Measurement:
    """When (UTC) and how a value was measured: method, RMS residual, condition number (`Measured.measured`)."""

    when: datetime
    method: str
    residual: float | None = None
    condition_number: float | None = None


@dataclass(frozen=True, kw_only=True)
class Measured:
    """The keys every measured table ends with: when (UTC) and how it was measured; `measured` reads them."""

    measured_at: Annotated[datetime, Meta(tz=True)]
    method: Annotated[str, text("a non-empty description of how it was measured")]
    residual: Annotated[float, number(ge=0.0)] | None = None
    condition_number: Annotated[float, number(ge=1.0)] | None = None

    def __post_init__(self) -> None:
        try:
            object.__setattr__(self, "measured_at", self.measured_at.astimezone(UTC))
        except (OverflowError, ValueError):
            raise Refused("measured_at", DATETIME_WHAT + " inside years 1-9999") from None

    @property
    def measured(self) -> Measurement:
        return Measurement(self.measured_at, self.method, self.residual, self.condition_number)


@dataclass(frozen=True)
class CuffGravity(Measured):
    """A cuff's weight model: mass (kg), centre of mass (3,) m and F/T offsets (6,) N, N·m, sensor frame."""

    mass_kg: Annotated[float, number("a mass in kg", ge=0.0, le=_MAX_CUFF_MASS_KG)]
    com_m: Vector3
    offset: Vector6


@dataclass(frozen=True)
class MountPose(Measured):
    """Pose of a sensor on its segment: translation (3,) m and rotation (3, 3) segment←sensor."""

    segment: CuffSegment
    translation_m: Vector3
    rotation: tuple[Vector3, Vector3, Vector3]

    def to_sensor_mount(self) -> SensorMount:
        """This pose as the body model's `daq.body.SensorMount`."""
        from daq.body import SensorMount

        return SensorMount(self.segment, np.array(self.translation_m), np.array(self.rotation))


@dataclass(frozen=True)
class CuffCalibration:
    """What is known of one cuff; None = not measured (zero weight / the body model's default mount)."""

    gravity: CuffGravity | None = None
    mount: MountPose | None = None


@dataclass(frozen=True)
class SensorBias(Measured):
    """One sensor's stationary bias (6,) N, N·m (sensor frame) for one variation."""

    bias: Vector6


MvnSign = Annotated[int, Meta(ge=-1, le=1, description="+1 or -1")]


@dataclass(frozen=True)
class MvnConvention(Measured):
    """MVN's joint-angle convention measured on a recording (`rhhi calibrate mvn`): per q joint name, the
    sign (+1 / -1) and zero offset (deg) that map MVN's joint angles onto q. Joints not named keep the
    built-in table's (daq.body.mvn.MVN_TO_Q)."""

    signs: Mapping[str, MvnSign] = field(default_factory=dict)
    offsets_deg: Mapping[str, Annotated[float, number("an angle in degrees", ge=-180.0, le=180.0)]] = field(
        default_factory=dict
    )

    def table(self) -> tuple[Any, ...]:
        """This convention as the body model's MVN → q table (`daq.body.mvn.mvn_table`)."""
        from daq.body import JOINT_NAMES
        from daq.body.mvn import mvn_table

        return mvn_table(
            {JOINT_NAMES.index(k): float(v) for k, v in self.signs.items()},
            {JOINT_NAMES.index(k): float(np.radians(v)) for k, v in self.offsets_deg.items()},
        )


@dataclass(frozen=True)
class Calibration:
    """The whole calibration file. `Calibration()` is "no calibration": zero mass, zero bias.

    cuffs: {sensor name: CuffCalibration}. variations: {variation: {sensor name: SensorBias}}.
    mvn: MVN's joint-angle convention, when measured (`[mvn]`, written only then).
    """

    cuffs: Mapping[SensorName, CuffCalibration] = field(default_factory=dict)
    variations: Mapping[str, Mapping[SensorName, SensorBias]] = field(default_factory=dict)
    schema_version: int = SCHEMA_VERSION
    mvn: MvnConvention | None = None

    def __post_init__(self) -> None:
        # Read-only views, so a loaded calibration cannot be changed behind the file's back.
        object.__setattr__(self, "cuffs", MappingProxyType(dict(self.cuffs)))
        variations = {str(k): MappingProxyType(dict(v)) for k, v in self.variations.items()}
        object.__setattr__(self, "variations", MappingProxyType(variations))

    # ---- reading values the way processing needs them

    def cuff(self, sensor: str) -> CuffCalibration:
        return self.cuffs.get(sensor, CuffCalibration())

    def cuff_mass_kg(self, sensor: str) -> float:
        gravity = self.cuff(sensor).gravity
        return 0.0 if gravity is None else gravity.mass_kg

    def cuff_com_m(self, sensor: str) -> np.ndarray:
        """(3,) m, sensor frame; zeros when not measured."""
        gravity = self.cuff(sensor).gravity
        return np.zeros(3) if gravity is None else np.array(gravity.com_m)

    def offset(self, sensor: str) -> np.ndarray:
        """(6,) F/T offset N, N·m; zeros when not measured."""
        gravity = self.cuff(sensor).gravity
        return np.zeros(6) if gravity is None else np.array(gravity.offset)

    def sensor_mounts(self, frame_of: Mapping[str, str] | None = None) -> dict[str, Any]:
        """{sensor frame: daq.body.SensorMount} of every measured mount, for the body model.

        frame_of: {sensor name: sensor frame} from the lab configuration; None when the
        sensors are named after their frames (as in the simulated lab).
        """
        mounts = {}
        for sensor, cuff in self.cuffs.items():
            if cuff.mount is not None:
                frame = sensor if frame_of is None else frame_of.get(sensor, sensor)
                mounts[frame] = cuff.mount.to_sensor_mount()
        return mounts

    def check_sensors(self, sensors: Sequence[str], source: str) -> None:
        """Refuse entries for sensors the lab configuration does not have (a misspelt cuff: no compensation)."""
        known = set(sensors)
        keys = [join_key("cuffs", name) for name in self.cuffs if name not in known]
        for variation, entries in self.variations.items():
            keys += [join_key(join_key("variations", variation), n) for n in entries if n not in known]
        if keys:
            expected = "a sensor of the lab configuration (" + ", ".join(sensors) + ")"
            raise _file_error(source, keys[0], expected)

    def has_bias(self, variation: str | int) -> bool:
        return str(variation) in self.variations

    def bias_for(self, variation: str | int, sensors: Sequence[str] = SENSOR_NAMES) -> np.ndarray:
        """(len(sensors), 6) N, N·m: the bias of each sensor for `variation`, zeros where none."""
        entries = self.variations.get(str(variation), {})
        out = np.zeros((len(sensors), 6))
        for i, sensor in enumerate(sensors):
            if sensor in entries:
                out[i] = entries[sensor].bias
        return out

    # ---- new calibrations with one more measurement

    def with_bias(
        self,
        variation: str | int,
        sensor_biases: Mapping[str, Sequence[float] | np.ndarray],
        *,
        when: datetime | None = None,
        method: str = "stationary mean",
        residual: float | None = None,
    ) -> Calibration:
        """A copy with `variation`'s bias set for each sensor in `sensor_biases` ((6,) N, N·m)."""
        variation = _check_name(str(variation), "variation", pattern=False)
        measured = _measurement(when, method, residual, None)
        entries = dict(self.variations.get(variation, {}))
        for sensor, bias in sensor_biases.items():
            entries[_check_name(sensor, "sensor")] = SensorBias(_vector(bias, 6, "bias"), **measured)
        variations = dict(self.variations)
        variations[variation] = entries
        return replace(self, variations=variations)

    def with_gravity(
        self,
        sensor: str,
        mass_kg: float,
        com_m: Sequence[float] | np.ndarray,
        offset: Sequence[float] | np.ndarray,
        *,
        when: datetime | None = None,
        method: str = "static poses, linear least squares",
        residual: float | None = None,
        condition_number: float | None = None,
    ) -> Calibration:
        """A copy with `sensor`'s cuff mass (kg), centre of mass (3,) m and offsets (6,) set."""
        mass = float(mass_kg)
        if not (0.0 <= mass <= _MAX_CUFF_MASS_KG):
            raise CalibrationDataError(f"mass_kg: expected 0-{_MAX_CUFF_MASS_KG:g} kg, got {mass!r}")
        gravity = CuffGravity(
            mass,
            _vector(com_m, 3, "com_m"),
            _vector(offset, 6, "offset"),
            **_measurement(when, method, residual, condition_number),
        )
        return self._with_cuff(sensor, gravity=gravity)

    def with_mvn(
        self,
        signs: Mapping[str, int],
        offsets_deg: Mapping[str, float],
        *,
        when: datetime | None = None,
        method: str = "rhhi calibrate mvn",
        residual: float | None = None,
    ) -> Calibration:
        """A copy with MVN's joint-angle convention: {q joint name: ±1} and {q joint name: deg}."""
        from daq.body import JOINT_NAMES

        for name in (*signs, *offsets_deg):
            if name not in JOINT_NAMES:
                raise CalibrationDataError(f"mvn: expected a joint name ({', '.join(JOINT_NAMES)}), got {name!r}")
        for name, sign in signs.items():
            if sign not in (-1, 1):
                raise CalibrationDataError(f"mvn.signs.{name}: expected +1 or -1, got {sign!r}")
        for name, value in offsets_deg.items():
            if not (np.isfinite(value) and -180.0 <= value <= 180.0):
                raise CalibrationDataError(f"mvn.offsets_deg.{name}: expected -180 to 180 deg, got {value!r}")
        convention = MvnConvention(
            signs={k: int(v) for k, v in signs.items()},
            offsets_deg={k: float(v) for k, v in offsets_deg.items()},
            **_measurement(when, method, residual, None),
        )
        return replace(self, mvn=convention)

    def with_mount(
        self,
        sensor: str,
        segment: str,
        translation_m: Sequence[float] | np.ndarray,
        rotation: Sequence[Sequence[float]] | np.ndarray,
        *,
        when: datetime | None = None,
        method: str = "measured by hand",
        residual: float | None = None,
    ) -> Calibration:
        """A copy with `sensor`'s mount pose: translation (3,) m, rotation (3, 3) segment←sensor."""
        if segment not in CUFF_SEGMENTS:
            raise CalibrationDataError(f"segment: expected one of {CUFF_SEGMENTS}, got {segment!r}")
        rot = np.asarray(rotation, dtype=float)
        if rot.shape != (3, 3) or not _is_rotation(rot):
            raise CalibrationDataError("rotation: expected a (3, 3) rotation matrix (orthonormal, det +1)")
        rows = [(float(a), float(b), float(c)) for a, b, c in rot]
        mount = MountPose(
            cast(CuffSegment, segment),  # one of CUFF_SEGMENTS, checked above
            _vector(translation_m, 3, "translation_m"),
            (rows[0], rows[1], rows[2]),
            **_measurement(when, method, residual, None),
        )
        return self._with_cuff(sensor, mount=mount)

    def _with_cuff(self, sensor: str, **changes: Any) -> Calibration:
        sensor = _check_name(sensor, "sensor")
        cuffs = dict(self.cuffs)
        cuffs[sensor] = replace(self.cuff(sensor), **changes)
        return replace(self, cuffs=cuffs)

    # ---- file form

    @classmethod
    def from_mapping(cls, data: Mapping[str, Any], source: str) -> Calibration:
        """Build from parsed TOML; any malformed or out-of-date field raises `CalibrationFileError`."""
        return _read_calibration(data, Checker(source, _file_error))

    def to_mapping(self) -> dict[str, Any]:
        return to_document(self)

    def to_toml(self) -> str:
        return dumps(
            self.to_mapping(),
            header=("rhhi calibration file; written by rhhi calibrate (see daq/calibration_file.py)",),
        )


NO_CALIBRATION = Calibration()
"""No calibration: zero cuff mass, zero offsets, zero bias, the body model's default mounts."""


def load_calibration(path: str | Path, *, missing_ok: bool = False) -> Calibration:
    """Read a calibration file; with `missing_ok`, a file that does not exist is NO_CALIBRATION."""
    if missing_ok and not Path(path).exists():
        return NO_CALIBRATION
    data, checker = read_toml(path, _file_error)
    return _read_calibration(data, checker)


def loads_calibration(raw: bytes, source: str) -> Calibration:
    """Read a calibration from bytes (e.g. an MCAP attachment); `source` names it in errors."""
    checker = Checker(source, _file_error)
    return _read_calibration(parse_toml(raw, checker), checker)


def save_calibration(cal: Calibration, path: str | Path) -> None:
    """Write atomically (daq.output.atomic_output): a temporary file in the same directory, fsync'd, renamed.

    An existing file is replaced: a calibration file is read, extended by one measurement and written back.
    """
    from daq.output import atomic_output

    path = Path(path)
    text = cal.to_toml()
    try:
        with atomic_output(path, force=True, text=True) as handle:
            handle.write(text)
    except OutputError as exc:
        raise CalibrationFileError(str(exc)) from None


# ---------------------------------------------------------------- reading


def _read_calibration(data: object, checker: Checker) -> Calibration:
    _check_schema_version(data, checker)
    cal = decode(data, Calibration, checker)
    for variation in cal.variations:
        if not variation.strip() or not variation.isprintable():
            checker.fail(join_key("variations", variation), "a variation name of printable characters", variation)
    if cal.mvn is not None:
        from daq.body import JOINT_NAMES

        for what in ("signs", "offsets_deg"):
            for name, value in getattr(cal.mvn, what).items():
                if name not in JOINT_NAMES:
                    checker.fail(join_key(f"mvn.{what}", name), "a joint name (" + ", ".join(JOINT_NAMES) + ")", name)
                if what == "signs" and value == 0:
                    checker.fail(join_key("mvn.signs", name), "+1 or -1", value)
    for sensor, cuff in cal.cuffs.items():
        at = join_key("cuffs", sensor)
        if cuff.gravity is not None and float(np.linalg.norm(cuff.gravity.com_m)) > _MAX_COM_M:
            expected = f"a centre of mass within {_MAX_COM_M:g} m of the sensor origin"
            checker.fail(f"{at}.gravity.com_m", expected, cuff.gravity.com_m)
        if cuff.mount is not None and not _is_rotation(np.array(cuff.mount.rotation)):
            expected = "a rotation matrix (orthonormal to 1e-6, determinant +1)"
            checker.fail(f"{at}.mount.rotation", expected, cuff.mount.rotation)
    return cal


def _check_schema_version(data: object, checker: Checker) -> None:
    """The version is read first and alone: a file of another version is not read as this one."""
    if not isinstance(data, Mapping):
        checker.fail("", "a table", data)
    if "schema_version" not in data:
        checker.fail("schema_version", "this key (it is required)")
    version = data["schema_version"]
    if isinstance(version, bool) or not isinstance(version, int):
        checker.fail("schema_version", f"the integer {SCHEMA_VERSION}", version)
    if version != SCHEMA_VERSION:
        age = "an older" if version < SCHEMA_VERSION else "a newer"
        checker.fail(
            "schema_version",
            f"{SCHEMA_VERSION} (the file is from {age} rhhi; re-run rhhi calibrate or convert it)",
            version,
        )


# ---------------------------------------------------------------- checks of Python-side inputs


def _is_rotation(rot: np.ndarray) -> bool:
    if rot.shape != (3, 3) or not np.all(np.isfinite(rot)):
        return False
    orthonormal = np.allclose(rot.T @ rot, np.eye(3), atol=_ROTATION_TOLERANCE, rtol=0.0)
    return bool(orthonormal and np.linalg.det(rot) > 0.0)


@overload
def _vector(values: Sequence[float] | np.ndarray, n: Literal[3], what: str) -> tuple[float, float, float]: ...
@overload
def _vector(
    values: Sequence[float] | np.ndarray, n: Literal[6], what: str
) -> tuple[float, float, float, float, float, float]: ...
def _vector(values: Sequence[float] | np.ndarray, n: int, what: str) -> tuple[float, ...]:
    arr = np.asarray(values, dtype=float)
    if arr.shape != (n,) or not np.all(np.isfinite(arr)):
        raise CalibrationDataError(f"{what}: expected ({n},) finite values, got shape {arr.shape}")
    return tuple(float(x) for x in arr)


def _check_name(name: str, what: str, *, pattern: bool = True) -> str:
    if not isinstance(name, str) or not name.strip() or not name.isprintable():
        raise CalibrationDataError(f"{what}: expected a name of printable characters, got {name!r}")
    if pattern and not re.fullmatch(_NAME_PATTERN, name):
        raise CalibrationDataError(f"{what}: expected a name of letters, digits, '_' or '-', got {name!r}")
    return name


def _measurement(when: datetime | None, method: str, residual: float | None, condition: float | None) -> dict[str, Any]:
    """The `Measured` fields of a new measurement (`when` None: now)."""
    if when is None:
        when = datetime.now(UTC)
    elif when.tzinfo is None or when.utcoffset() is None:
        raise CalibrationDataError(f"when: expected a timezone-aware datetime, got {when!r}")
    if not isinstance(method, str) or not method:
        raise CalibrationDataError(f"method: expected a non-empty string, got {method!r}")
    if residual is not None and not (np.isfinite(residual) and residual >= 0):
        raise CalibrationDataError(f"residual: expected a finite number >= 0, got {residual!r}")
    if condition is not None and not (np.isfinite(condition) and condition >= 1):
        raise CalibrationDataError(f"condition_number: expected a finite number >= 1, got {condition!r}")
    return {
        "measured_at": when.astimezone(UTC),
        "method": method,
        "residual": None if residual is None else float(residual),
        "condition_number": None if condition is None else float(condition),
    }
