"""load_model: a model file from an unknown learner, a newer format or learner version, bad params or
array shapes is one ModelFileError line; arbitrary or corrupted files never raise anything else."""

from __future__ import annotations

import io
import json
import zipfile
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from learners import registry
from learners.base import META_KEY, MODEL_FORMAT, MODEL_FORMAT_VERSION
from learners.errors import ModelFileError, PluginError
from learners.testing import synthetic_demonstrations

FIXTURE_SETTINGS = settings(suppress_health_check=[HealthCheck.function_scoped_fixture], max_examples=60)


@pytest.fixture
def model_file(ridge_plugin: str, tmp_path: Path) -> Path:
    learner = registry.create_learner(ridge_plugin, alpha=0.25).fit(synthetic_demonstrations())
    learner.provenance = {"sessions": ["a.mcap", "b.mcap"], "pair": "P03", "task": "spoon", "variations": ["A", "B"]}
    return learner.save(tmp_path / "ridge.npz")


def read_members(path: Path) -> tuple[dict, dict[str, np.ndarray]]:
    with np.load(path, allow_pickle=False) as npz:
        members = {k: npz[k] for k in npz.files}
    return json.loads(str(members.pop(META_KEY))), members


def write_members(path: Path, meta: dict, members: dict[str, np.ndarray]) -> Path:
    with open(path, "wb") as fh:
        np.savez(fh, **{META_KEY: np.array(json.dumps(meta))}, **members)
    return path


def load_error(path: Path) -> str:
    with pytest.raises(ModelFileError) as info:
        registry.load_model(path)
    message = str(info.value)
    assert "\n" not in message and str(path) in message
    return message


def test_round_trip_restores_params_and_provenance(model_file: Path) -> None:
    learner = registry.load_model(model_file)
    assert learner.name == "ridge" and learner.is_fitted
    assert learner.get_params() == {"alpha": 0.25}
    assert learner.provenance["pair"] == "P03"
    assert learner.provenance["sessions"] == ["a.mcap", "b.mcap"]


def test_unknown_learner(model_file: Path, tmp_path: Path) -> None:
    meta, members = read_members(model_file)
    meta["learner"] = "quantum_gp"
    message = load_error(write_members(tmp_path / "m.npz", meta, members))
    assert "'quantum_gp' is not an installed learner" in message and "ridge" in message


def test_newer_format_version(model_file: Path, tmp_path: Path) -> None:
    meta, members = read_members(model_file)
    meta["format_version"] = MODEL_FORMAT_VERSION + 1
    assert "format_version" in load_error(write_members(tmp_path / "m.npz", meta, members))


@pytest.mark.parametrize("version", ["2", "1.1", "banana"])
def test_incompatible_learner_version(model_file: Path, tmp_path: Path, version: str) -> None:
    meta, members = read_members(model_file)
    meta["learner_version"] = version
    message = load_error(write_members(tmp_path / "m.npz", meta, members))
    assert "learner_version" in message and version in message


@pytest.mark.parametrize(
    ("file_version", "class_version", "ok"),
    [
        ("1", "1", True),
        ("1.2", "1.3", True),
        ("1.4", "1.3", False),
        ("2", "1", False),
        ("1", "2", False),
        ("1.0", "1", True),
        ("dev", "dev", True),
        ("dev", "dev2", False),
    ],
)
def test_version_rule(file_version: str, class_version: str, ok: bool) -> None:
    if ok:
        registry.check_version("m.npz", "x", file_version, class_version)
    else:
        with pytest.raises(ModelFileError, match="learner_version"):
            registry.check_version("m.npz", "x", file_version, class_version)


def test_wrong_array_shape_names_the_array(model_file: Path, tmp_path: Path) -> None:
    meta, members = read_members(model_file)
    members["weights"] = members["weights"][:, :9]
    meta["arrays"]["weights"] = list(members["weights"].shape)
    message = load_error(write_members(tmp_path / "m.npz", meta, members))
    assert "weights" in message and "(21, 10)" in message


def test_unknown_stored_param(model_file: Path, tmp_path: Path) -> None:
    meta, members = read_members(model_file)
    meta["params"]["colour"] = "red"
    message = load_error(write_members(tmp_path / "m.npz", meta, members))
    assert "unknown parameter(s) colour" in message


def state_plugin_source(cls: str, set_state_body: str, imports: str = "") -> str:
    """A learner plugin module whose fit stores three ones and whose set_state runs `set_state_body`."""
    return f'''
{imports}import numpy as np
from learners.base import Learner
from learners.hookspecs import hookimpl

class {cls}(Learner):
    name = "{cls.lower()}"
    def __init__(self):
        super().__init__()
        self._w = None
    @property
    def is_fitted(self):
        return self._w is not None
    def fit(self, demos):
        self._w = np.ones(3)
        return self
    def reproduce(self, frames):
        raise NotImplementedError
    def get_state(self):
        return {{"w": self._w}}
    def set_state(self, arrays):
        {set_state_body}

@hookimpl
def rhhi_learners():
    return [{cls}]
'''


def test_plugin_exception_in_set_state_becomes_model_file_error(make_plugin, tmp_path: Path) -> None:
    source = state_plugin_source("Fragile", 'self._w = arrays["w"][[0, 1, 2]]  # indexes its state unchecked')
    make_plugin("fragile", {"fragile_plugin": source}, {"fragile": "fragile_plugin"})
    path = registry.create_learner("fragile").fit([]).save(tmp_path / "f.npz")
    meta, members = read_members(path)
    del members["w"]
    del meta["arrays"]["w"]
    assert "KeyError" in load_error(write_members(tmp_path / "g.npz", meta, members))
    members["w"] = np.ones(2)
    meta["arrays"]["w"] = [2]
    assert "IndexError" in load_error(write_members(tmp_path / "g.npz", meta, members))


def test_not_a_zip_and_missing_file(ridge_plugin: str, tmp_path: Path) -> None:
    (tmp_path / "x.npz").write_bytes(b"PK\x03\x04 definitely not a zip")
    load_error(tmp_path / "x.npz")
    with pytest.raises(ModelFileError, match="no such model file"):
        registry.load_model(tmp_path / "absent.npz")


def _assert_only_model_file_error(path: Path) -> None:
    try:
        learner = registry.load_model(path)
    except ModelFileError as exc:
        assert "\n" not in str(exc)
    else:
        assert learner.is_fitted


@FIXTURE_SETTINGS
@given(data=st.binary(max_size=2048))
def test_arbitrary_bytes(ridge_plugin: str, tmp_path: Path, data: bytes) -> None:
    path = tmp_path / "arb.npz"
    path.write_bytes(data)
    _assert_only_model_file_error(path)


@FIXTURE_SETTINGS
@given(
    position=st.floats(0.0, 1.0, exclude_max=True),
    length=st.integers(1, 64),
    junk=st.binary(min_size=1, max_size=64),
    truncate=st.booleans(),
)
def test_corrupted_model_file(model_file: Path, tmp_path: Path, position, length, junk, truncate) -> None:
    good = model_file.read_bytes()
    at = int(position * len(good))
    data = good[:at] if truncate else good[:at] + junk + good[at + length :]
    path = tmp_path / "bad.npz"
    path.write_bytes(data)
    _assert_only_model_file_error(path)


json_values = st.recursive(
    st.none() | st.booleans() | st.integers() | st.floats(allow_nan=False) | st.text(max_size=8),
    lambda children: st.lists(children, max_size=4) | st.dictionaries(st.text(max_size=8), children, max_size=4),
    max_leaves=12,
)
arrays = st.sampled_from(
    [
        np.zeros(0),
        np.ones((21, 10)),
        np.ones((21, 10), dtype=np.int32),
        np.full((21, 10), np.inf),
        np.ones((2, 3, 4)),
        np.array(1.5),
        np.array(["text"]),
        np.ones((10, 21)),
    ]
)


@FIXTURE_SETTINGS
@given(
    meta_changes=st.dictionaries(
        st.sampled_from(
            ["format", "format_version", "learner", "learner_version", "params", "provenance", "arrays", "extra"]
        ),
        json_values,
        max_size=4,
    ),
    state=st.dictionaries(st.sampled_from(["weights", "other", "w"]), arrays, max_size=3),
    declare_actual=st.booleans(),
)
def test_arbitrary_metadata_and_arrays(ridge_plugin: str, tmp_path: Path, meta_changes, state, declare_actual) -> None:
    meta = {
        "format": MODEL_FORMAT,
        "format_version": MODEL_FORMAT_VERSION,
        "learner": "ridge",
        "learner_version": "1",
        "params": {"alpha": 0.1},
        "provenance": {},
        "arrays": {k: list(v.shape) for k, v in state.items()} if declare_actual else {},
    }
    meta.update(meta_changes)
    buffer = io.BytesIO()
    np.savez(buffer, **{META_KEY: np.array(json.dumps(meta))}, **state)
    path = tmp_path / "meta.npz"
    path.write_bytes(buffer.getvalue())
    _assert_only_model_file_error(path)


def test_pickled_member_is_refused(ridge_plugin: str, tmp_path: Path, model_file: Path) -> None:
    meta, members = read_members(model_file)
    path = tmp_path / "pickled.npz"
    with open(path, "wb") as fh:
        np.savez(fh, **{META_KEY: np.array(json.dumps(meta))}, weights=np.array([object()], dtype=object))
    assert zipfile.is_zipfile(path)
    load_error(path)


def test_name_clash_refuses_only_that_learner(model_file: Path, make_plugin, tmp_path: Path) -> None:
    source = (
        "from learners.hookspecs import hookimpl\nimport plugins.lut\n"
        "class Lut2(plugins.lut.Lut):\n    pass\n"
        "@hookimpl\ndef rhhi_learners():\n    return [Lut2]\n"
    )
    make_plugin("copycat", {"copycat_plugin": source}, {"copycat": "copycat_plugin"})
    assert registry.load_model(model_file).name == "ridge"
    with pytest.raises(PluginError, match="'lut' is provided twice"):
        registry.learner_infos()  # the listing functions still report the clash
    meta, members = read_members(model_file)
    meta["learner"] = "lut"
    assert "provided twice" in load_error(write_members(tmp_path / "m.npz", meta, members))


def _lut_file(tmp_path: Path) -> Path:
    return registry.create_learner("lut").fit(synthetic_demonstrations()).save(tmp_path / "lut.npz")


@pytest.mark.parametrize(
    ("key", "value"),
    [("filter_order", 1_000_000), ("filter_order", 10**200), ("cutoff_hz", -1.0), ("cutoff_hz", "fast")],
)
def test_unbounded_parameters_in_a_crafted_file_are_refused_at_load(tmp_path: Path, key: str, value: object) -> None:
    """Issue 15 item 3: a LUT with filter_order=1000000 used to never finish loading."""
    meta, members = read_members(_lut_file(tmp_path))
    meta["params"][key] = value
    message = load_error(write_members(tmp_path / "crafted.npz", meta, members))
    assert f"params: {key}: expected" in message


def test_tpgmm_parameters_are_bounded_too() -> None:
    with pytest.raises(PluginError, match="max_iter: expected an integer 1 <= x <= 100000"):
        registry.create_learner("tpgmm", max_iter=10**9)
    with pytest.raises(PluginError, match="init: expected one of 'time', 'kmeans\\+\\+'"):
        registry.create_learner("tpgmm", init="random")


@pytest.mark.parametrize("text", ["[" * 100_000 + "]" * 100_000, '{"format": ' + "9" * 5000 + "}"])
def test_deep_nesting_and_huge_integers_in_the_metadata_are_one_line(tmp_path: Path, text: str) -> None:
    """Issue 15 item 11: RecursionError / ValueError (int digits limit) used to escape as tracebacks."""
    path = tmp_path / "m.npz"
    with open(path, "wb") as fh:
        np.savez(fh, **{META_KEY: np.array(text)})
    assert "invalid JSON" in load_error(path)


def test_a_plugin_raising_system_exit_in_set_state_is_a_model_file_error(make_plugin, tmp_path: Path) -> None:
    source = state_plugin_source("Quitter", "sys.exit(4)", imports="import sys\n")
    make_plugin("quitter", {"quitter_plugin": source}, {"quitter": "quitter_plugin"})
    path = registry.create_learner("quitter").fit([]).save(tmp_path / "q.npz")
    assert "SystemExit" in load_error(path)
