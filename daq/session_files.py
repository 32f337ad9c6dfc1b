"""What `session.start` decides before the recorder opens a file: its path and the subject it is scaled to."""

from __future__ import annotations

import re
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

from daq.errors import ControlError


def new_session_path(out_dir: Path, pair: str, task: str, now: datetime | None = None) -> Path:
    """A new file in out_dir named by the UTC start time, pair and task; never an existing file's name."""
    stamp = (now or datetime.now(UTC)).strftime("%Y%m%dT%H%M%SZ")
    safe = re.sub(r"[^A-Za-z0-9_.-]+", "-", f"{stamp}_pair{pair}_{task}")
    path = out_dir / f"{safe}.mcap"
    k = 2
    while path.exists():
        path = out_dir / f"{safe}-{k}.mcap"
        k += 1
    return path


def session_subject(request: dict[str, Any], height_m: float, mass_kg: float) -> dict[str, Any]:
    """The request's `subject` (default: the configured one), checked: {height_m, mass_kg, ...} as floats."""
    subject = dict(request.get("subject") or {"height_m": height_m, "mass_kg": mass_kg})
    try:
        height, mass = float(subject["height_m"]), float(subject["mass_kg"])
    except (KeyError, TypeError, ValueError):
        raise ControlError("session.start: subject: expected {height_m: number, mass_kg: number}") from None
    if not (0.5 <= height <= 2.5 and 10 <= mass <= 300):
        raise ControlError(f"session.start: subject: expected 0.5-2.5 m and 10-300 kg, got {height} m, {mass} kg")
    return {**subject, "height_m": height, "mass_kg": mass}
