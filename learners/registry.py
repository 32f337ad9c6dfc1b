"""The learner registry: one pluggy plugin manager, built-ins, entry points, model loading.

Loading order (``get_plugin_manager``):

1. the hookspecs of ``learners.hookspecs``;
2. the built-in plugins named in ``BUILTIN_PLUGINS`` (``plugins.tpgmm``,
   ``plugins.lut``), imported by name so that ``learners`` never imports
   ``plugins`` at module level; the allow-list does NOT apply to them — they
   always load, as the default plugins of datasette and pytest do;
3. every entry point of the group ``rhhi.learners``, filtered by the
   ``RHHI_LOAD_PLUGINS`` allow-list: unset = all, empty = none, otherwise a
   comma-separated list of entry-point names.

A plugin that fails to import, to register, or whose hook raises or returns
something other than Learner subclasses is reported by name (a
``RuntimeWarning``) and kept in ``failed_plugins()``; it never stops the
others from loading.
"""

from __future__ import annotations

import importlib
import importlib.metadata
import inspect
import os
import re
import threading
import warnings
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any, cast

import pluggy

from learners import hookspecs
from learners.base import Learner, read_model_file
from learners.errors import LearnerError, ModelFileError, PluginError
from learners.params import check_param_bounds

ALLOW_LIST_ENV = "RHHI_LOAD_PLUGINS"

# Module names, not imports: `learners` may not import `plugins` (DESIGN.md, rooms).
BUILTIN_PLUGINS: tuple[str, ...] = ("plugins.tpgmm", "plugins.lut")


@dataclass(frozen=True)
class PluginInfo:
    """Where a registered plugin came from.

    name: the pluggy plugin name (entry-point name, or the module name of a built-in);
    package, version: the distribution providing it ("rhhi" for the built-ins);
    builtin: True for the modules of BUILTIN_PLUGINS; source: how it was found (for messages).
    """

    name: str
    package: str
    version: str
    builtin: bool
    source: str = ""


@dataclass(frozen=True)
class FailedPlugin:
    """A plugin that was skipped: its name, where it came from, and why (one line)."""

    name: str
    source: str
    reason: str


@dataclass(frozen=True)
class LearnerInfo:
    """One available learner: registry name, class, providing plugin, one-line summary."""

    name: str
    cls: type[Learner]
    plugin: PluginInfo

    @property
    def summary(self) -> str:
        doc = inspect.getdoc(self.cls) or ""
        return doc.strip().splitlines()[0] if doc.strip() else ""


class _Registry:
    """The loaded plugin manager plus what it learned while loading (state, so a class)."""

    def __init__(self) -> None:
        self.pm = pluggy.PluginManager(hookspecs.PROJECT_NAME)
        self.pm.add_hookspecs(hookspecs)
        self.infos: dict[str, PluginInfo] = {}
        self.failed: list[FailedPlugin] = []
        self._learners: dict[str, LearnerInfo] | None = None
        self._conflicts: list[str] = []

    def fail(self, name: str, source: str, exc: BaseException | str) -> None:
        reason = exc if isinstance(exc, str) else f"{type(exc).__name__}: {exc}"
        reason = _one_line(reason)
        self.failed.append(FailedPlugin(name=name, source=source, reason=reason))
        warnings.warn(
            f"rhhi: learner plugin {name!r} ({source}) skipped: {reason}",
            RuntimeWarning,
            stacklevel=3,
        )

    def register(self, plugin: object, info: PluginInfo, source: str) -> None:
        try:
            self.pm.register(plugin, name=info.name)
        except Exception as exc:  # pluggy.PluginValidationError, ValueError (already registered)
            self.fail(info.name, source, exc)
            return
        self.infos[info.name] = info

    def load_builtins(self) -> None:
        version = _distribution_version("rhhi")
        for module_name in BUILTIN_PLUGINS:
            try:
                module = importlib.import_module(module_name)
            except Exception as exc:
                self.fail(module_name, "built-in", exc)
                continue
            self.register(module, PluginInfo(module_name, "rhhi", version, True, "built-in"), "built-in")

    def load_entry_points(self) -> None:
        allowed = allow_list()
        seen: set[str] = set()
        for ep in importlib.metadata.entry_points(group=hookspecs.ENTRY_POINT_GROUP):
            if allowed is not None and ep.name not in allowed:
                continue
            dist = getattr(ep, "dist", None)
            package = (dist.metadata["Name"] if dist is not None else None) or "?"
            version = (dist.version if dist is not None else None) or "?"
            source = f"entry point {ep.value!r} of {package} {version}"
            if ep.name in seen or ep.name in self.infos:
                self.fail(ep.name, source, "another plugin is already registered under this name")
                continue
            seen.add(ep.name)
            try:
                plugin = ep.load()
            except Exception as exc:
                self.fail(ep.name, source, exc)
                continue
            self.register(plugin, PluginInfo(ep.name, package, version, False, source), source)
        if allowed:
            for name in sorted(allowed - seen):
                warnings.warn(
                    f"rhhi: {ALLOW_LIST_ENV} names {name!r} but no installed package declares "
                    f"an entry point of that name in group {hookspecs.ENTRY_POINT_GROUP!r}",
                    RuntimeWarning,
                    stacklevel=3,
                )

    def check_pending(self) -> None:
        """pluggy's check_pending, per plugin: a plugin with an unknown hook is skipped."""
        while True:
            try:
                self.pm.check_pending()
                return
            except pluggy.PluginValidationError as exc:
                name = self.pm.get_name(exc.plugin) or repr(exc.plugin)
                self._drop(name, exc)

    def learners(self) -> dict[str, LearnerInfo]:
        if self._learners is not None:
            return self._learners
        found: dict[str, LearnerInfo] = {}
        conflicts: list[str] = []
        # Each implementation is called on its own, so one plugin whose hook raises
        # is skipped by name instead of breaking the whole hook call.
        for impl in self.pm.hook.rhhi_learners.get_hookimpls():
            info = self.infos.get(impl.plugin_name) or PluginInfo(impl.plugin_name, "?", "?", False)
            try:
                classes = list(cast("Iterable[Any]", impl.function()))  # what the plugin returned: checked below
            except Exception as exc:
                self._drop(impl.plugin_name, exc)
                continue
            bad = [c for c in classes if not (isinstance(c, type) and issubclass(c, Learner))]
            unnamed = [c for c in classes if c not in bad and not (isinstance(c.name, str) and c.name)]
            if bad or unnamed:
                what = bad[0] if bad else unnamed[0]
                why = "is not a Learner subclass" if bad else "has no registry name (class attribute `name`)"
                self._drop(impl.plugin_name, f"rhhi_learners returned {what!r}, which {why}")
                continue
            for cls in classes:
                prior = found.get(cls.name)
                if prior is not None and prior.cls is not cls:
                    conflicts.append(
                        f"learner name {cls.name!r} is provided twice: by {_describe(prior)} "
                        f"and by {_describe(LearnerInfo(cls.name, cls, info))}"
                    )
                    continue
                found[cls.name] = LearnerInfo(cls.name, cls, info)
        self._conflicts = conflicts
        self._learners = found
        return found

    def conflicts(self) -> list[str]:
        self.learners()
        return list(self._conflicts)

    def _drop(self, plugin_name: str, exc: BaseException | str) -> None:
        info = self.infos.pop(plugin_name, None)
        source = info.source if info is not None and info.source else "plugin"
        plugin = self.pm.get_plugin(plugin_name)
        if plugin is not None:
            self.pm.unregister(plugin, name=plugin_name)
        self.fail(plugin_name, source, exc)


def _describe(entry: LearnerInfo) -> str:
    cls = entry.cls
    return (
        f"{cls.__module__}.{cls.__qualname__} (plugin {entry.plugin.name!r}, "
        f"package {entry.plugin.package} {entry.plugin.version})"
    )


def _one_line(text: str) -> str:
    return re.sub(r"\s*\n\s*", " ", str(text)).strip()


def _distribution_version(name: str) -> str:
    try:
        return importlib.metadata.version(name)
    except importlib.metadata.PackageNotFoundError:
        return "?"


def allow_list() -> frozenset[str] | None:
    """The RHHI_LOAD_PLUGINS allow-list: None when unset (load all), else the entry-point names."""
    raw = os.environ.get(ALLOW_LIST_ENV)
    if raw is None:
        return None
    return frozenset(part.strip() for part in raw.split(",") if part.strip())


_LOCK = threading.Lock()
_LOADED: _Registry | None = None


def _registry() -> _Registry:
    global _LOADED
    with _LOCK:  # the daemon may ask from several threads at once; load once
        if _LOADED is None:
            registry = _Registry()
            registry.load_builtins()
            registry.load_entry_points()
            registry.check_pending()
            registry.learners()  # calls each hook once, now, so failures are known at load time
            _LOADED = registry
        return _LOADED


def get_plugin_manager() -> pluggy.PluginManager:
    """The one plugin manager (built once, then cached): hookspecs, built-ins, entry points."""
    return _registry().pm


def clear_cache() -> None:
    """Forget the loaded plugins, so the next call re-reads entry points and RHHI_LOAD_PLUGINS."""
    global _LOADED
    with _LOCK:
        _LOADED = None
    importlib.invalidate_caches()


def failed_plugins() -> list[FailedPlugin]:
    """The plugins skipped while loading (and why), in the order they failed."""
    registry = _registry()
    registry.learners()  # hooks that raise are only found when called
    return list(registry.failed)


def plugin_infos() -> dict[str, PluginInfo]:
    """The registered plugins by name: where each came from."""
    registry = _registry()
    registry.learners()
    return dict(registry.infos)


def learner_infos() -> dict[str, LearnerInfo]:
    """Every available learner with its providing plugin; raises PluginError on duplicate names."""
    registry = _registry()
    found = registry.learners()
    conflicts = registry.conflicts()
    if conflicts:
        raise PluginError("; ".join(conflicts))
    return dict(found)


def available_learners() -> dict[str, type[Learner]]:
    """Registry name -> learner class, for every loaded plugin. PluginError on duplicate names."""
    return {name: entry.cls for name, entry in sorted(learner_infos().items())}


def _constructor_parameters(cls: type[Learner]) -> tuple[list[str], bool]:
    """The keyword parameters the constructor accepts, and whether it takes **kwargs."""
    sig = inspect.signature(cls)
    names = [
        p.name
        for p in sig.parameters.values()
        if p.kind in (inspect.Parameter.POSITIONAL_OR_KEYWORD, inspect.Parameter.KEYWORD_ONLY)
    ]
    var_kw = any(p.kind is inspect.Parameter.VAR_KEYWORD for p in sig.parameters.values())
    return names, var_kw


def _construct(cls: type[Learner], params: Mapping[str, Any], error: type[LearnerError], where: str) -> Learner:
    names, var_kw = _constructor_parameters(cls)
    unknown = sorted(set(params) - set(names)) if not var_kw else []
    if unknown:
        accepted = ", ".join(names) if names else "none"
        raise error(f"{where}: unknown parameter(s) {', '.join(unknown)} (accepted: {accepted})")
    bounds = getattr(cls, "param_bounds", None)
    if isinstance(bounds, Mapping):
        check_param_bounds(params, bounds, where, error)
    try:
        return cls(**params)
    except LearnerError as exc:
        raise error(f"{where}: {_one_line(str(exc))}") from exc
    except (TypeError, ValueError, OverflowError) as exc:
        raise error(f"{where}: bad parameters {dict(params)!r}: {_one_line(str(exc))}") from exc
    except (Exception, SystemExit) as exc:  # plugin code: its failure on these parameters is theirs
        raise error(f"{where}: the learner's constructor raised {type(exc).__name__}: {_one_line(str(exc))}") from exc


def learner_parameters(name: str) -> list[str]:
    """The constructor parameter names of learner `name` (for help texts)."""
    cls = _learner_class(name, PluginError, "create_learner")
    return _constructor_parameters(cls)[0]


def _learner_class(name: str, error: type[LearnerError], where: str) -> type[Learner]:
    learners = available_learners()
    if name not in learners:
        available = ", ".join(sorted(learners)) or "none installed"
        raise error(f"{where}: unknown learner {name!r} (available: {available})")
    return learners[name]


def create_learner(name: str, **params: Any) -> Learner:
    """A new, unfitted learner `name` with constructor parameters `params`. Raises PluginError."""
    cls = _learner_class(name, PluginError, "learner")
    return _construct(cls, params, PluginError, f"learner {name!r}")


def _version_tuple(version: str) -> tuple[int, ...] | None:
    if re.fullmatch(r"\d+(\.\d+)*", version):
        parts = [int(part) for part in version.split(".")]
        while len(parts) > 1 and parts[-1] == 0:  # "1.0" is "1"
            parts.pop()
        return tuple(parts)
    return None


def check_version(path: str | Path, learner: str, file_version: str, class_version: str) -> None:
    """The compatibility rule of learner versions; raises ModelFileError.

    Dotted-integer versions ("2", "1.3"): the major number must match, and a file
    written by a newer minor version than the installed class is refused. Other
    version strings must match exactly.
    """
    if file_version == class_version:
        return
    file_v, class_v = _version_tuple(file_version), _version_tuple(class_version)
    if file_v is None or class_v is None:
        raise ModelFileError(
            f"{path}: learner_version: file has {learner} version {file_version!r}, "
            f"the installed {learner} is version {class_version!r}"
        )
    if file_v[0] != class_v[0] or file_v > class_v:
        newer = "newer" if file_v > class_v else "older, incompatible"
        raise ModelFileError(
            f"{path}: learner_version: file was written by {learner} version {file_version} "
            f"({newer}), the installed {learner} is version {class_version}"
        )


def load_model(path: str | Path) -> Learner:
    """A fitted learner read from a model file (see learners.base); raises ModelFileError.

    Finds the class by the file's learner name among the available learners,
    checks the learner version, constructs it with the stored parameters,
    restores the fitted state (`set_state`) and the training provenance.
    """
    model = read_model_file(path)
    path = model.path
    registry = _registry()
    learners = {name: entry.cls for name, entry in registry.learners().items()}
    # A name clash elsewhere does not stop loading a file of an unambiguous learner.
    clashes = [c for c in registry.conflicts() if f"learner name {model.learner!r} " in c]
    if clashes:
        raise ModelFileError(f"{path}: learner: cannot choose a class: {clashes[0]}")
    cls = learners.get(model.learner)
    if cls is None:
        available = ", ".join(sorted(learners)) or "none installed"
        raise ModelFileError(f"{path}: learner: {model.learner!r} is not an installed learner (available: {available})")
    check_version(path, model.learner, model.learner_version, str(cls.version))
    learner = _construct(cls, model.params, ModelFileError, f"{path}: params")
    try:
        learner.set_state(model.arrays)
    except (Exception, SystemExit) as exc:  # any plugin failure on a bad file is the file's fault
        message = _one_line(str(exc)) or type(exc).__name__
        if not isinstance(exc, ModelFileError):
            message = f"{type(exc).__name__}: {message}"
        if str(path) not in message:
            message = f"{path}: {message}"
        raise ModelFileError(message) from exc
    if not learner.is_fitted:
        raise ModelFileError(f"{path}: {model.learner}: set_state did not leave the learner fitted")
    learner.provenance = dict(model.provenance)
    return learner


__all__ = [
    "ALLOW_LIST_ENV",
    "BUILTIN_PLUGINS",
    "FailedPlugin",
    "LearnerInfo",
    "PluginInfo",
    "allow_list",
    "available_learners",
    "check_version",
    "clear_cache",
    "create_learner",
    "failed_plugins",
    "get_plugin_manager",
    "learner_infos",
    "learner_parameters",
    "load_model",
    "plugin_infos",
]
