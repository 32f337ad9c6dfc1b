"""The hooks a learner plugin implements (pluggy project name ``rhhi``).

A plugin is a module or object with functions decorated by ``hookimpl``;
third-party packages expose it through the entry-point group
``rhhi.learners``. The built-in learners in ``plugins/`` use the same hooks.
"""

from __future__ import annotations

import pluggy

from learners.base import Learner

PROJECT_NAME = "rhhi"
ENTRY_POINT_GROUP = "rhhi.learners"

hookspec = pluggy.HookspecMarker(PROJECT_NAME)
hookimpl = pluggy.HookimplMarker(PROJECT_NAME)


@hookspec
def rhhi_learners() -> list[type[Learner]]:  # type: ignore[empty-body]  # a hookspec: pluggy never runs its body
    """Return the learner classes this plugin provides.

    Each class subclasses ``learners.base.Learner`` and sets a unique ``name``
    (the name users pass to ``--learner`` and that model files record).
    """
