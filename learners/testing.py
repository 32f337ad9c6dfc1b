"""The conformance suite every learner plugin can run in its own tests (like check_estimator).

Use it with a *factory*: a learner class, a zero-argument callable returning a
new unfitted learner (e.g. ``lambda: TpGmm(k_range=(1, 3), seed=0)``), or an
unfitted learner instance (cloned from its parameters)::

    from learners.testing import check_learner, parametrize_with_checks

    check_learner(MyLearner)                 # runs every check, raises AssertionError

    @parametrize_with_checks([MyLearner, lambda: MyLearner(alpha=0.1)])
    def test_conformance(learner_factory, check):
        check(learner_factory)

The checks use ``synthetic_demonstrations()`` (numpy only, no hw_sim) unless
you pass your own demonstrations. The save/load check goes through
``learners.registry.load_model``, so the plugin must be installed (its entry
point visible) when the suite runs.
"""

from __future__ import annotations

import functools
import json
import tempfile
from collections.abc import Callable, Iterable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from learners.base import N_DOF, Demonstration, Learner, Reproducer, TaskFrames
from learners.errors import DemonstrationError, ModelFileError, NotFittedError

Factory = Callable[[], Learner]
Check = Callable[..., None]

SAMPLE_PERIOD_S = 0.01  # the 100 Hz grid of daq.sync
STEP_TOLERANCE = 1e-9


# --------------------------------------------------------------------------- data


def _minimum_jerk(q_from: np.ndarray, q_to: np.ndarray, n: int) -> np.ndarray:
    """n samples (n, 10) of a minimum-jerk path from q_from to q_to, endpoints included."""
    s = np.linspace(0.0, 1.0, n)[:, None]
    shape = 10 * s**3 - 15 * s**4 + 6 * s**5
    return q_from + (q_to - q_from) * shape


def synthetic_demonstrations(
    variations: Sequence[str] = ("A", "B", "C"),
    n_repetitions: int = 2,
    n_samples: int = 120,
    n_task_points: int = 3,
    seed: int = 0,
    noise: float = 0.01,
) -> list[Demonstration]:
    """Demonstrations of a synthetic therapist whose torque depends on q relative to the task points.

    Each variation shifts the task postures (P, 10) rad; each repetition adds a
    little noise to them. The arm moves through the task postures on minimum-jerk
    paths (sampled at 100 Hz); the torque is a spring towards the next task
    posture, a damper on qdot and a small posture-dependent term (N·m).
    Returns len(variations) * n_repetitions demonstrations, each t (J,), q, qdot,
    tau (J, 10), task_points (P,).
    """
    if n_task_points < 2 or n_samples < 2 * n_task_points:
        raise DemonstrationError(
            f"synthetic_demonstrations: need n_task_points >= 2 and n_samples >= 2 * n_task_points, "
            f"got {n_task_points} and {n_samples}"
        )
    rng = np.random.default_rng(seed)
    base = rng.uniform(-0.4, 0.4, size=(n_task_points, N_DOF))
    stiffness = np.diag(rng.uniform(2.0, 6.0, N_DOF))
    damping = np.diag(rng.uniform(0.2, 0.8, N_DOF))
    coupling = rng.normal(0.0, 0.3, size=(N_DOF, N_DOF))
    task_points = np.linspace(0, n_samples - 1, n_task_points).round().astype(np.int64)
    t = np.arange(n_samples) * SAMPLE_PERIOD_S
    demos = []
    for v_index, variation in enumerate(variations):
        shift = rng.uniform(-0.25, 0.25, size=N_DOF) * (1 + v_index % 3)
        for repetition in range(1, n_repetitions + 1):
            postures = base + shift + rng.normal(0.0, 0.02, size=base.shape)
            segments = [
                _minimum_jerk(postures[i], postures[i + 1], task_points[i + 1] - task_points[i] + 1)
                for i in range(n_task_points - 1)
            ]
            q = np.vstack([segments[0]] + [seg[1:] for seg in segments[1:]])
            qdot = np.gradient(q, SAMPLE_PERIOD_S, axis=0)
            target = postures[
                np.minimum(np.searchsorted(task_points, np.arange(n_samples), "right"), n_task_points - 1)
            ]
            tau = (
                (target - q) @ stiffness - qdot @ damping + np.sin(q) @ coupling + rng.normal(0.0, noise, size=q.shape)
            )
            demos.append(
                Demonstration(
                    t=t.copy(),
                    q=q,
                    qdot=qdot,
                    tau=tau,
                    task_points=task_points.copy(),
                    variation=str(variation),
                    repetition=repetition,
                )
            )
    return demos


@functools.cache
def _default_demos() -> tuple[Demonstration, ...]:
    return tuple(synthetic_demonstrations())


def _copy(demo: Demonstration) -> Demonstration:
    return Demonstration(
        t=demo.t.copy(),
        q=demo.q.copy(),
        qdot=demo.qdot.copy(),
        tau=demo.tau.copy(),
        task_points=demo.task_points.copy(),
        variation=demo.variation,
        repetition=demo.repetition,
        meta=dict(demo.meta),
    )


def _split(demos: Sequence[Demonstration] | None) -> tuple[list[Demonstration], list[Demonstration]]:
    """(training demos, demos of one variation held out of training)."""
    # Copies, so that a learner that modifies its input cannot spoil the data of later checks.
    demos = [_copy(d) for d in (_default_demos() if demos is None else demos)]
    if not demos:
        raise DemonstrationError("the conformance suite needs at least one demonstration")
    labels = list(dict.fromkeys(d.variation for d in demos))
    if len(labels) < 2:
        return demos, demos
    held = [d for d in demos if d.variation == labels[-1]]
    return [d for d in demos if d.variation != labels[-1]], held


# --------------------------------------------------------------------------- helpers


def as_factory(learner: type[Learner] | Factory | Learner) -> Factory:
    """A zero-argument factory of new unfitted learners from a class, factory or unfitted instance."""
    if isinstance(learner, Learner):
        cls, params = type(learner), learner.get_params()
        return lambda: cls(**params)
    if not callable(learner):
        raise TypeError(f"expected a Learner class, factory or instance, got {learner!r}")
    return learner


def _new(factory: Factory) -> Learner:
    learner = as_factory(factory)()
    assert isinstance(learner, Learner), f"the factory returned {type(learner).__name__}, not a learners.base.Learner"
    return learner


def _fitted(factory: Factory, demos: Sequence[Demonstration]) -> Learner:
    return _new(factory).fit(demos)


def _label(learner: Learner) -> str:
    return f"{type(learner).__name__} ({learner.name!r})"


def _predictions(learner: Learner, frames: TaskFrames, demos: Sequence[Demonstration]) -> np.ndarray:
    reproducer = learner.reproduce(frames)
    return np.stack([reproducer.predict(d.q, d.qdot) for d in demos])


def _expect_error(kind: type[Exception], what: str, call: Callable[[], Any], must_say: str = "") -> None:
    """Assert that call() raises `kind` with a one-line message (containing must_say)."""
    try:
        call()
    except kind as exc:
        message = str(exc)
        assert message.strip(), f"{what}: raised {type(exc).__name__} with an empty message"
        assert "\n" not in message.strip(), f"{what}: the message is not one line: {message!r}"
        if must_say:
            assert must_say.lower() in message.lower(), f"{what}: the message {message!r} does not mention {must_say!r}"
        return
    except Exception as exc:
        raise AssertionError(
            f"{what}: expected learners.errors.{kind.__name__}, got {type(exc).__name__}: {exc}"
        ) from exc
    raise AssertionError(f"{what}: expected learners.errors.{kind.__name__}, nothing was raised")


def _json_round_trip(value: Any) -> Any:
    return json.loads(json.dumps(value, default=_json_default))


def _json_default(value: Any) -> Any:
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, np.ndarray):
        return value.tolist()
    raise TypeError(f"not JSON-serialisable: {type(value).__name__}")


# --------------------------------------------------------------------------- checks


def check_constructor_stores_params(factory: Factory, demos: Sequence[Demonstration] | None = None) -> None:
    """The constructor only stores parameters: JSON-able, re-constructible, nothing learned yet."""
    learner = _new(factory)
    label = _label(learner)
    assert isinstance(learner.name, str) and learner.name, f"{label}: `name` must be a non-empty str"
    assert isinstance(learner.version, str) and learner.version, f"{label}: `version` must be a str"
    assert not learner.is_fitted, f"{label}: is_fitted is True before fit"
    params = learner.get_params()
    assert isinstance(params, dict), f"{label}: get_params() returned {type(params).__name__}"
    try:
        stored = _json_round_trip(params)
    except (TypeError, ValueError) as exc:
        raise AssertionError(f"{label}: get_params() is not JSON-serialisable ({exc})") from exc
    # load_model rebuilds learners from JSON parameters (tuples come back as lists).
    try:
        rebuilt = type(learner)(**stored)
    except Exception as exc:
        raise AssertionError(f"{label}: cannot be rebuilt from its JSON parameters {stored}: {exc}") from exc
    assert _json_round_trip(rebuilt.get_params()) == stored, (
        f"{label}: rebuilt from {stored}, get_params() gives {rebuilt.get_params()}"
    )
    for attr, value in vars(learner).items():
        if attr in ("params", "provenance"):
            continue
        if value is None:
            continue  # a slot for learned state (or a hook such as `progress`), still empty
        assert not attr.startswith("_"), (
            f"{label}: the constructor set {attr} = {type(value).__name__}; learned state "
            f"belongs to fit (private attributes must start as None)"
        )
        assert attr in params, f"{label}: the constructor set attribute {attr!r}, which is not a parameter"


def check_sklearn_params(factory: Factory, demos: Sequence[Demonstration] | None = None) -> None:
    """scikit-learn's conventions: get_params(deep=...), set_params(**p) returns self, an unfitted equal clone."""
    learner = _new(factory)
    label = _label(learner)
    shallow = learner.get_params(deep=False)
    assert isinstance(shallow, dict), f"{label}: get_params(deep=False) returned {type(shallow).__name__}"
    deep = learner.get_params(deep=True)
    assert all(deep[k] == v or deep[k] is v for k, v in shallow.items()), f"{label}: get_params(deep=True) drops keys"
    assert learner.set_params() is learner and learner.set_params(**shallow) is learner, (
        f"{label}: set_params must return self"
    )
    assert _json_round_trip(learner.get_params(deep=False)) == _json_round_trip(shallow), (
        f"{label}: set_params(**get_params()) changed the parameters"
    )
    _expect_error(ValueError, "set_params(no_such_parameter=1)", lambda: learner.set_params(no_such_parameter=1))
    fitted = _new(factory)
    fitted.fit(_split(demos)[0])  # not `_fitted`: whether fit returns self is check_fit_returns_self's to say
    twin = fitted.__sklearn_clone__()
    assert type(twin) is type(fitted) and twin is not fitted, f"{label}: the clone is not a new {type(fitted).__name__}"
    assert not twin.is_fitted, f"{label}: a clone must be unfitted"
    assert _json_round_trip(twin.get_params(deep=False)) == _json_round_trip(fitted.get_params(deep=False)), (
        f"{label}: the clone's parameters differ"
    )


def check_fit_returns_self(factory: Factory, demos: Sequence[Demonstration] | None = None) -> None:
    """fit returns the learner itself, leaves it fitted and does not modify the demonstrations."""
    train, _ = _split(demos)
    before = [(d.q.copy(), d.qdot.copy(), d.tau.copy(), d.task_points.copy()) for d in train]
    learner = _new(factory)
    result = learner.fit(train)
    assert result is learner, f"{_label(learner)}: fit returned {result!r}, not self"
    assert learner.is_fitted, f"{_label(learner)}: is_fitted is False after fit"
    for d, (q, qdot, tau, tp) in zip(train, before, strict=True):
        for name, old, new in (
            ("q", q, d.q),
            ("qdot", qdot, d.qdot),
            ("tau", tau, d.tau),
            ("task_points", tp, d.task_points),
        ):
            assert np.array_equal(old, new), f"{_label(learner)}: fit modified the demonstrations' {name}"


def check_output_shapes(factory: Factory, demos: Sequence[Demonstration] | None = None) -> None:
    """reproduce gives a Reproducer; predict -> (N, 10) float64, step -> (10,) float64, finite."""
    train, _ = _split(demos)
    learner = _fitted(factory, train)
    label = _label(learner)
    reproducer = learner.reproduce(TaskFrames.from_demonstration(train[0]))
    assert isinstance(reproducer, Reproducer), f"{label}: reproduce returned {type(reproducer).__name__}"
    demo = train[0]
    tau = reproducer.predict(demo.q, demo.qdot)
    assert isinstance(tau, np.ndarray), f"{label}: predict returned {type(tau).__name__}"
    assert tau.shape == (demo.n_samples, N_DOF), f"{label}: predict shape {tau.shape}"
    assert tau.dtype == np.float64, f"{label}: predict dtype {tau.dtype}, expected float64"
    assert np.all(np.isfinite(tau)), f"{label}: predict returned NaN or inf"
    one = reproducer.predict(demo.q[:1], demo.qdot[:1])
    assert one.shape == (1, N_DOF), f"{label}: predict on one row gave shape {one.shape}"
    reproducer.reset()
    tau1 = reproducer.step(demo.q[0], demo.qdot[0])
    assert isinstance(tau1, np.ndarray), f"{label}: step returned {type(tau1).__name__}"
    assert tau1.shape == (N_DOF,), f"{label}: step shape {tau1.shape}, expected ({N_DOF},)"
    assert tau1.dtype == np.float64, f"{label}: step dtype {tau1.dtype}, expected float64"
    assert np.all(np.isfinite(tau1)), f"{label}: step returned NaN or inf"


def check_predict_step_agree(factory: Factory, demos: Sequence[Demonstration] | None = None) -> None:
    """step over a trial after reset equals predict over it (to 1e-9), twice; predict ignores steps."""
    train, held = _split(demos)
    learner = _fitted(factory, train)
    label = _label(learner)
    reproducer = learner.reproduce(TaskFrames.mean_of(held))
    for demo in (train[0], held[-1]):
        batch = reproducer.predict(demo.q, demo.qdot)
        scale = max(1.0, float(np.max(np.abs(batch))))
        for run in (1, 2):
            reproducer.reset()
            online = np.stack([reproducer.step(q, qd) for q, qd in zip(demo.q, demo.qdot, strict=True)])
            worst = float(np.max(np.abs(online - batch)))
            assert worst <= STEP_TOLERANCE * scale, (
                f"{label}: step run {run} after reset differs from predict by up to {worst:.3g} N·m"
            )
        # predict starts from a reset state, whatever steps came before.
        reproducer.reset()
        for q, qd in zip(demo.q[:5], demo.qdot[:5], strict=True):
            reproducer.step(q, qd)
        again = reproducer.predict(demo.q, demo.qdot)
        assert np.allclose(again, batch, rtol=0.0, atol=STEP_TOLERANCE * scale), (
            f"{label}: predict after some steps differs from predict from a reset state"
        )


def check_save_load_round_trip(factory: Factory, demos: Sequence[Demonstration] | None = None) -> None:
    """save -> learners.registry.load_model -> same class, params, provenance and predictions."""
    from learners.registry import available_learners, load_model

    train, held = _split(demos)
    learner = _fitted(factory, train)
    label = _label(learner)
    registered = available_learners().get(learner.name)
    assert registered is type(learner), (
        f"{label}: the registry maps {learner.name!r} to {registered!r}; install the plugin "
        f"(entry point group 'rhhi.learners') so that load_model can find the class"
    )
    learner.provenance = {"sessions": ["s1.mcap"], "pair": "P01", "task": "cup", "variations": ["A"]}
    frames = TaskFrames.mean_of(held)
    expected = _predictions(learner, frames, held)
    with tempfile.TemporaryDirectory() as tmp:
        path = learner.save(Path(tmp) / "model.npz")
        assert path.exists(), f"{label}: save returned {path}, which does not exist"
        loaded = load_model(path)
    assert type(loaded) is type(learner), f"{label}: load_model gave {type(loaded).__name__}"
    assert loaded.is_fitted, f"{label}: the loaded learner is not fitted"
    assert _json_round_trip(loaded.get_params()) == _json_round_trip(learner.get_params()), (
        f"{label}: params after load {loaded.get_params()} != {learner.get_params()}"
    )
    assert loaded.provenance == learner.provenance, f"{label}: provenance not restored"
    got = _predictions(loaded, frames, held)
    scale = max(1.0, float(np.max(np.abs(expected))))
    assert np.allclose(got, expected, rtol=0.0, atol=1e-12 * scale), (
        f"{label}: predictions after save/load differ by up to {np.max(np.abs(got - expected)):.3g}"
    )


def _rewrite_model(src: Path, dst: Path, change: Callable[[dict[str, np.ndarray]], None]) -> None:
    """Copy a model file, changing its state arrays (and their declared shapes) with `change`."""
    from learners.base import META_KEY

    with np.load(src, allow_pickle=False) as npz:
        members = {k: npz[k] for k in npz.files}
    meta = json.loads(str(members.pop(META_KEY)))
    change(members)
    meta["arrays"] = {k: list(v.shape) for k, v in members.items()}
    with open(dst, "wb") as fh:
        # numpy declares savez(*args, allow_pickle: bool, **kwds): mypy matches the arrays against allow_pickle too
        np.savez(fh, **{META_KEY: np.array(json.dumps(meta))}, **members)  # type: ignore[arg-type]


def check_bad_model_state(factory: Factory, demos: Sequence[Demonstration] | None = None) -> None:
    """A model file whose state array has the wrong shape, or is missing, gives ModelFileError."""
    from learners.registry import load_model

    train, _ = _split(demos)
    learner = _fitted(factory, train)
    label = _label(learner)
    state = learner.get_state()
    assert isinstance(state, dict) and state, f"{label}: get_state() returned no arrays"
    with tempfile.TemporaryDirectory() as tmp:
        good = learner.save(Path(tmp) / "good.npz")
        for key in state:
            bad = Path(tmp) / "bad.npz"

            def widen(members: dict[str, np.ndarray], key: str = key) -> None:
                members[key] = np.stack([members[key], members[key]], axis=-1)

            _rewrite_model(good, bad, widen)
            _expect_error(
                ModelFileError, f"{label}: load_model with {key!r} of a wrong shape", functools.partial(load_model, bad)
            )

            def drop(members: dict[str, np.ndarray], key: str = key) -> None:
                del members[key]

            _rewrite_model(good, bad, drop)
            _expect_error(
                ModelFileError, f"{label}: load_model with {key!r} missing", functools.partial(load_model, bad)
            )


def check_bad_inputs(factory: Factory, demos: Sequence[Demonstration] | None = None) -> None:
    """Empty or wrong demonstration lists, NaN, wrong shapes, not fitted: learners.errors, one line."""
    train, _ = _split(demos)
    label = _label(_new(factory))
    frames = TaskFrames.from_demonstration(train[0])
    _expect_error(DemonstrationError, f"{label}: fit([])", lambda: _new(factory).fit([]))
    _expect_error(DemonstrationError, f"{label}: fit([array])", lambda: _new(factory).fit([np.zeros((5, 10))]))  # type: ignore[list-item]  # wrong on purpose
    d0 = train[0]
    fewer = Demonstration(
        t=d0.t, q=d0.q, qdot=d0.qdot, tau=d0.tau, task_points=d0.task_points[:-1], variation=d0.variation, repetition=99
    )
    _expect_error(
        DemonstrationError,
        f"{label}: fit with different numbers of task points",
        lambda: _new(factory).fit([*train, fewer]),
    )
    unfitted = _new(factory)
    _expect_error(NotFittedError, f"{label}: reproduce before fit", lambda: unfitted.reproduce(frames))
    with tempfile.TemporaryDirectory() as tmp:
        _expect_error(NotFittedError, f"{label}: save before fit", lambda: unfitted.save(Path(tmp) / "m.npz"))

    learner = _fitted(factory, train)
    # Other numbers of task frames: either a Reproducer or a clear DemonstrationError.
    more = TaskFrames(q=np.vstack([frames.q, frames.q[:1]]), qdot=np.vstack([frames.qdot, frames.qdot[:1]]))
    try:
        learner.reproduce(more)
    except DemonstrationError:
        pass
    except Exception as exc:
        raise AssertionError(
            f"{label}: reproduce with {more.n_frames} task frames (trained on {frames.n_frames}) "
            f"raised {type(exc).__name__}: {exc}; expected a Reproducer or DemonstrationError"
        ) from exc
    reproducer = learner.reproduce(frames)
    q, qdot = d0.q[:20].copy(), d0.qdot[:20].copy()
    q_nan = q.copy()
    q_nan[3, 4] = np.nan
    qdot_inf = qdot.copy()
    qdot_inf[0, 0] = np.inf
    cases: list[tuple[str, Callable[[], Any], str]] = [
        ("predict with NaN in q", lambda: reproducer.predict(q_nan, qdot), "nan"),
        ("predict with inf in qdot", lambda: reproducer.predict(q, qdot_inf), ""),
        ("predict with q (N, 9)", lambda: reproducer.predict(q[:, :9], qdot), "shape"),
        ("predict with qdot of another length", lambda: reproducer.predict(q, qdot[:-1]), "shape"),
        ("predict with 1-D q", lambda: reproducer.predict(q[0], qdot[0]), "shape"),
        ("step with q (9,)", lambda: reproducer.step(q[0, :9], qdot[0]), "shape"),
        ("step with a batch (N, 10)", lambda: reproducer.step(q, qdot), "shape"),
        ("step with NaN", lambda: reproducer.step(q_nan[3], qdot[3]), "nan"),
    ]
    for what, call, must_say in cases:
        _expect_error(DemonstrationError, f"{label}: {what}", call, must_say)


def check_determinism(factory: Factory, demos: Sequence[Demonstration] | None = None) -> None:
    """Two fits from the factory, and a second fit of the same learner, predict identically."""
    train, held = _split(demos)
    frames = TaskFrames.mean_of(held)
    first = _fitted(factory, train)
    p1 = _predictions(first, frames, held)
    p2 = _predictions(_fitted(factory, train), frames, held)
    assert np.array_equal(p1, p2), (
        f"{_label(first)}: two fits with the same parameters (seed) differ by up to "
        f"{np.max(np.abs(p1 - p2)):.3g}; fix the random seed in the parameters"
    )
    first.fit(train)
    p3 = _predictions(first, frames, held)
    assert np.array_equal(p1, p3), f"{_label(first)}: fitting the same learner twice changes predictions"


def check_reproduce_other_variation(factory: Factory, demos: Sequence[Demonstration] | None = None) -> None:
    """Reproduce on the task frames of an unseen variation; reproducers are independent."""
    train, held = _split(demos)
    learner = _fitted(factory, train)
    label = _label(learner)
    seen = learner.reproduce(TaskFrames.from_demonstration(train[0]))
    before = seen.predict(train[0].q, train[0].qdot)
    unseen = learner.reproduce(TaskFrames.mean_of(held))
    for demo in held:
        tau = unseen.predict(demo.q, demo.qdot)
        assert tau.shape == (demo.n_samples, N_DOF) and np.all(np.isfinite(tau)), (
            f"{label}: predictions on the unseen variation {demo.variation!r} are not finite (N, 10)"
        )
    # A shifted set of frames, further than any demonstration.
    far = TaskFrames.from_demonstration(held[0])
    far = TaskFrames(q=far.q + 0.3, qdot=far.qdot)
    tau = learner.reproduce(far).predict(held[0].q + 0.3, held[0].qdot)
    assert np.all(np.isfinite(tau)), f"{label}: predictions on shifted task frames are not finite"
    after = seen.predict(train[0].q, train[0].qdot)
    assert np.array_equal(before, after), f"{label}: creating another reproducer changed the predictions of the first"


CHECKS: tuple[Check, ...] = (
    check_constructor_stores_params,
    check_sklearn_params,
    check_fit_returns_self,
    check_output_shapes,
    check_predict_step_agree,
    check_save_load_round_trip,
    check_bad_model_state,
    check_bad_inputs,
    check_determinism,
    check_reproduce_other_variation,
)


def all_checks(demos: Sequence[Demonstration] | None = None) -> list[Check]:
    """Every check, each a callable check(factory) (bound to `demos` when given)."""
    if demos is None:
        return list(CHECKS)
    demos = list(demos)
    return [functools.update_wrapper(functools.partial(c, demos=demos), c) for c in CHECKS]


def check_learner(
    factory: type[Learner] | Factory | Learner,
    demos: Sequence[Demonstration] | None = None,
) -> None:
    """Run every conformance check on learners made by `factory`; AssertionError names the check."""
    factory = as_factory(factory)
    for check in CHECKS:
        try:
            check(factory, demos)
        except AssertionError as exc:
            raise AssertionError(f"{check.__name__}: {exc}") from exc


def _factory_id(factory: Any) -> str:
    if isinstance(factory, Learner):
        return type(factory).__name__
    if isinstance(factory, functools.partial):
        args = ",".join([str(a) for a in factory.args] + [f"{k}={v}" for k, v in factory.keywords.items()])
        return f"{getattr(factory.func, '__name__', 'factory')}({args})"
    name = getattr(factory, "__name__", None)
    return name if name and name != "<lambda>" else repr(factory)


def parametrize_with_checks(
    factories: Iterable[type[Learner] | Factory | Learner],
    demos: Sequence[Demonstration] | None = None,
) -> Any:
    """A pytest.mark.parametrize over (learner_factory, check) for every factory and check.

    The decorated test takes ``learner_factory`` and ``check`` and calls
    ``check(learner_factory)``.
    """
    import pytest

    params, ids = [], []
    for factory in factories:
        made = as_factory(factory)
        for check in all_checks(demos):
            params.append((made, check))
            ids.append(f"{_factory_id(factory)}-{check.__name__}")
    return pytest.mark.parametrize(("learner_factory", "check"), params, ids=ids)


__all__ = [
    "CHECKS",
    "all_checks",
    "as_factory",
    "check_bad_inputs",
    "check_bad_model_state",
    "check_constructor_stores_params",
    "check_determinism",
    "check_fit_returns_self",
    "check_learner",
    "check_output_shapes",
    "check_predict_step_agree",
    "check_reproduce_other_variation",
    "check_save_load_round_trip",
    "parametrize_with_checks",
    "synthetic_demonstrations",
]
