"""The closed loop's compiled stepping (hw_sim.patient_kernel) against the numpy loop it replaces."""

from __future__ import annotations

import numpy as np
import pytest

from hw_sim import patient, patient_kernel
from hw_sim import scenario as sc

pytestmark = pytest.mark.skipif(not patient_kernel.AVAILABLE, reason="numba (the `fast` extra) is not installed")


@pytest.fixture(autouse=True)
def _as_it_was(monkeypatch):
    """Whether the kernel is loaded is process state: each test leaves it as it found it."""
    monkeypatch.setattr(patient_kernel, "_kernel", patient_kernel._kernel)


def _recorded_calls(monkeypatch, persona: str, variation: int) -> list[tuple[tuple, dict]]:
    """The arguments of every simulate call of one trial (the trial itself generated with the numpy loop)."""
    calls: list[tuple[tuple, dict]] = []

    def numpy_loop(*args, **kwargs):
        calls.append((args, kwargs))
        return patient.simulate(*args, compiled=False, **kwargs)

    monkeypatch.setattr(sc, "simulate", numpy_loop)
    pair = sc.make_pair(0, 1)
    sc.generate_trial(pair, persona, variation, 1, sc.patient_body(pair))
    return calls


@pytest.mark.parametrize(("persona", "variation"), [("P1", 2), ("P2", 5), ("P3", 1)])
def test_the_kernel_steps_the_arm_as_the_numpy_loop(monkeypatch, persona, variation):
    calls = _recorded_calls(monkeypatch, persona, variation)
    assert calls
    for args, kwargs in calls:
        reference = patient.simulate(*args, compiled=False, **kwargs)
        compiled = patient.simulate(*args, compiled=True, **kwargs)
        assert compiled.shape == reference.shape
        np.testing.assert_allclose(compiled, reference, rtol=0.0, atol=1e-12)
        assert np.abs(compiled - args[1]).max() > 1e-3  # the therapist moved the arm: not a trivial case


def test_a_whole_trial_is_the_same_with_and_without_the_kernel(monkeypatch):
    pair = sc.make_pair(0, 2)
    body = sc.patient_body(pair)
    assert patient_kernel.load() is not None  # as the cohort writer does: simulate then uses it
    assert patient_kernel.loaded() is not None
    fast = sc.generate_trial(pair, "P2", 3, 2, body)
    monkeypatch.setattr(patient_kernel, "_kernel", None)  # not loaded: simulate keeps the numpy loop
    assert patient_kernel.loaded() is None
    slow = sc.generate_trial(pair, "P2", 3, 2, body)
    np.testing.assert_allclose(fast.q, slow.q, rtol=0.0, atol=1e-12)
    np.testing.assert_allclose(fast.tau, slow.tau, rtol=0.0, atol=1e-9)
