"""Trials: cut the /interaction stream into trials by the trial.start / trial.stop / mark events of /events."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from daq.events import EVENT_MARK, EVENT_TRIAL_START, EVENT_TRIAL_STOP
from daq.samples import N_JOINTS


@dataclass(frozen=True)
class Event:
    """One /events record: kind, host monotonic ns, and its fields."""

    kind: str
    t_ns: int
    fields: dict[str, Any]


@dataclass
class Trial:
    """One trial (trial.start .. trial.stop) of the /interaction stream.

    t_ns: (N,) monotonic ns; t: (N,) s since the trial's first sample; q, qdot,
    tau: (N, 10) rad, rad/s, N·m; wrenches: (N, 3, 6); tau_true: (N, 10) ground
    truth interpolated onto t_ns (simulated sessions) or None; task_points: (K,)
    sample indices of the marks, in the order marked; task_point_ids: (K,) the
    task point index each mark named.
    """

    index: int
    variation: Any
    repetition: Any
    start_ns: int
    stop_ns: int
    t_ns: np.ndarray
    t: np.ndarray
    q: np.ndarray
    qdot: np.ndarray
    tau: np.ndarray
    wrenches: np.ndarray
    tau_true: np.ndarray | None
    task_points: np.ndarray
    task_point_ids: np.ndarray
    missing: list[tuple[str, ...]]


def split_trials(
    events: Sequence[Event],
    interaction: Mapping[str, np.ndarray],
    missing: Sequence[tuple[str, ...]] | None = None,
    ground_truth: Mapping[str, np.ndarray] | None = None,
) -> list[Trial]:
    """Cut /interaction into trials by trial.start / trial.stop events (a start without stop runs to the end).

    A sample belongs to a trial when start_ns ≤ t_ns ≤ stop_ns; a mark maps to
    the first sample at or after it.
    """
    t_all = interaction["t_ns"]
    trials: list[Trial] = []
    open_start: Event | None = None
    spans: list[tuple[Event, int]] = []
    for event in events:
        if event.kind == EVENT_TRIAL_START:
            if open_start is not None:  # a start without a stop: the new start ends it
                spans.append((open_start, event.t_ns - 1))
            open_start = event
        elif event.kind == EVENT_TRIAL_STOP and open_start is not None:
            spans.append((open_start, event.t_ns))
            open_start = None
    if open_start is not None:
        spans.append((open_start, int(t_all[-1]) if t_all.size else open_start.t_ns))
    marks = [e for e in events if e.kind == EVENT_MARK]
    for index, (start, stop_ns) in enumerate(spans):
        lo = int(np.searchsorted(t_all, start.t_ns, side="left"))
        hi = int(np.searchsorted(t_all, stop_ns, side="right"))
        t_ns = t_all[lo:hi]
        tau_true = None
        if ground_truth is not None and ground_truth["t_ns"].size:
            gt_t = ground_truth["t_ns"].astype(float)
            tau_true = np.stack(
                [
                    np.interp(t_ns.astype(float), gt_t, ground_truth["tau"][:, j], left=np.nan, right=np.nan)
                    for j in range(N_JOINTS)
                ],
                axis=1,
            ).reshape(-1, N_JOINTS)
        points: list[int] = []
        ids: list[int] = []
        for mark in marks:
            if start.t_ns <= mark.t_ns <= stop_ns:
                k = int(np.searchsorted(t_ns, mark.t_ns, side="left"))
                if k < t_ns.size:
                    points.append(k)
                    raw_id = mark.fields.get("index", len(ids))
                    ids.append(int(raw_id) if isinstance(raw_id, int | float) else len(ids))
        trials.append(
            Trial(
                index=index,
                variation=start.fields.get("variation"),
                repetition=start.fields.get("repetition"),
                start_ns=start.t_ns,
                stop_ns=stop_ns,
                t_ns=t_ns,
                t=(t_ns - t_ns[0]) / 1e9 if t_ns.size else np.zeros(0),
                q=interaction["q"][lo:hi],
                qdot=interaction["qdot"][lo:hi],
                tau=interaction["tau"][lo:hi],
                wrenches=interaction["wrenches"][lo:hi],
                tau_true=tau_true,
                task_points=np.array(points, dtype=np.int64),
                task_point_ids=np.array(ids, dtype=np.int64),
                missing=list(missing[lo:hi]) if missing is not None else [],
            )
        )
    return trials
