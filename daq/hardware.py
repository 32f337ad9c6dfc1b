"""Find a simulated-hardware provider by name through the `rhhi.simulators` entry points (daq never imports hw_sim).

A provider is a class installed by some package under the entry-point group
``rhhi.simulators``; the project's own is ``lab = "hw_sim.lab:SimulatedLab"``.
What `rhhi daq run --simulate` expects of it (duck-typed, see docs/daemon.md):

* ``Provider(config, *, speed, seed, pair, task, faults=None, duration_s=None)``
* ``.clock`` with ``monotonic_ns()``, ``sleep(seconds)`` and ``speed``
* ``.start() -> LabConfig`` (the configuration rewritten to reach the simulators), ``.stop()``
* ``.script() -> list of steps`` with ``.t_s`` (clock seconds), ``.cmd`` and ``.params``
* ``.cuff_gravity() -> {sensor name: (mass_kg, com_m (3,))}`` (the cuffs the simulator weighs)
* optional ``.ground_truth_tau(t_ns) -> (10,) | None`` (recorded on /ground_truth/tau)
"""

from __future__ import annotations

from importlib.metadata import entry_points
from typing import Any

from daq.errors import DaqError

GROUP = "rhhi.simulators"


def provider_names() -> list[str]:
    """Names of the installed simulated-hardware providers."""
    return sorted(ep.name for ep in entry_points(group=GROUP))


def load_provider(name: str = "lab") -> Any:
    """The provider class registered as `name` in the `rhhi.simulators` entry-point group."""
    matches = [ep for ep in entry_points(group=GROUP) if ep.name == name]
    if not matches:
        installed = ", ".join(provider_names()) or "none"
        raise DaqError(
            f"simulated hardware: no provider named {name!r} in the entry-point group {GROUP!r} "
            f"(installed: {installed}); install the project with `pip install -e .` so hw_sim registers 'lab'"
        )
    try:
        return matches[0].load()
    except Exception as exc:  # an installed but broken provider: say which and why
        raise DaqError(f"simulated hardware: provider {name!r} ({matches[0].value}) cannot be loaded: {exc}") from exc
