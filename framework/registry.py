"""Entry-point discovery of plugins: lazy, loud about failures, strict about names.

Each family has an entry-point group (``sparsectl.embedders``, ...). An entry point's name must be
the plugin's name (its ``Config.type``); a plugin that fails to import, is not a subclass of its
family, leaves one of the family's abstract methods unimplemented, or disagrees about its name is
listed with its distribution, version and the error, and
every other plugin still works. Two plugins with one name in a group are both refused, and the
error names both distributions.
"""

from __future__ import annotations

import importlib.metadata as md
import inspect
import threading
import traceback
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from typing import Any

from sparsectl.plugin import FAMILIES, Plugin, plugin_name

GROUPS: dict[str, str] = {slot: base.group for slot, base in FAMILIES.items()}
"""Config slot -> entry-point group."""

_SHORT = {group.split(".", 1)[1]: group for group in GROUPS.values()}


class PluginError(LookupError):
    """A plugin could not be found or loaded; the message says which and why."""


def resolve_group(group: str) -> str:
    """Accept ``sparsectl.embedders``, ``embedders`` or the slot name ``embedder``."""
    if group in GROUPS.values():
        return group
    if group in _SHORT:
        return _SHORT[group]
    if group in GROUPS:
        return GROUPS[group]
    known = ", ".join(sorted(_SHORT))
    raise PluginError(f"unknown plugin group {group!r} (known: {known})")


@dataclass(frozen=True)
class PluginInfo:
    """One discovered entry point: where it comes from and whether it loaded."""

    group: str
    name: str
    distribution: str
    version: str
    value: str
    ok: bool
    error: str | None = None
    cls: type[Plugin[Any]] | None = None

    def as_json(self) -> dict[str, Any]:
        return {
            "group": self.group,
            "name": self.name,
            "distribution": self.distribution,
            "version": self.version,
            "value": self.value,
            "ok": self.ok,
            "error": self.error,
        }


def _format_exc(exc: BaseException) -> str:
    return "".join(traceback.format_exception_only(type(exc), exc)).strip()


class Registry:
    """Discovers and caches plugins per group. ``entry_points`` is injectable for tests."""

    def __init__(self, entry_points: Callable[[str], Iterable[md.EntryPoint]] | None = None):
        self._entry_points = entry_points or self._installed_entry_points
        self._all_eps: Any = None  # importlib.metadata's EntryPoints (SelectableGroups in 3.11)
        self._cache: dict[str, list[PluginInfo]] = {}
        self._eps: dict[str, list[md.EntryPoint]] = {}
        self._loaded: dict[tuple[str, str, str], PluginInfo] = {}
        self._lock = threading.RLock()

    def _installed_entry_points(self, group: str) -> Iterable[md.EntryPoint]:
        # One scan of the installed distributions for all groups (each per-group call of
        # importlib.metadata rescans every dist-info: a tenth of `sparsectl validate`).
        if self._all_eps is None:
            self._all_eps = md.entry_points()
        return self._all_eps.select(group=group)

    def refresh(self) -> None:
        """Forget what was discovered (after installing or removing distributions)."""
        with self._lock:
            self._all_eps = None
            self._cache.clear()
            self._loaded.clear()
            self._eps.clear()

    def _entry_points_of(self, group: str) -> list[md.EntryPoint]:
        if group not in self._eps:
            self._eps[group] = sorted(self._entry_points(group), key=lambda e: (e.name, e.value))
        return self._eps[group]

    def discover(self, group: str) -> list[PluginInfo]:
        """All entry points of a group, loaded, with errors side by side with the good ones."""
        group = resolve_group(group)
        with self._lock:
            if group not in self._cache:
                infos = [self._load(group, ep) for ep in self._entry_points_of(group)]
                self._cache[group] = _reject_duplicates(infos)
            return list(self._cache[group])

    def named(self, group: str, name: str) -> list[PluginInfo]:
        """The entry points called ``name`` in a group, loading only those (what building and
        validating a config need: a run imports the plugins it uses, not every installed one)."""
        group = resolve_group(group)
        with self._lock:
            if group in self._cache:
                return [i for i in self._cache[group] if i.name == name]
            eps = [ep for ep in self._entry_points_of(group) if ep.name == name]
            return _reject_duplicates([self._load(group, ep) for ep in eps])

    def all(self) -> list[PluginInfo]:
        """Every plugin of every family."""
        return [info for group in GROUPS.values() for info in self.discover(group)]

    def _load(self, group: str, ep: md.EntryPoint) -> PluginInfo:
        key = (group, ep.name, ep.value)
        if key not in self._loaded:
            self._loaded[key] = self._load_uncached(group, ep)
        return self._loaded[key]

    def _load_uncached(self, group: str, ep: md.EntryPoint) -> PluginInfo:
        base = next(b for b in FAMILIES.values() if b.group == group)
        dist = ep.dist.name if ep.dist is not None else "<unknown>"
        version = ep.dist.version if ep.dist is not None else "?"
        common: dict[str, Any] = dict(
            group=group, name=ep.name, distribution=dist, version=version, value=ep.value
        )
        try:
            obj = ep.load()
        except BaseException as exc:  # noqa: BLE001 - a broken plugin must not stop discovery
            if isinstance(exc, KeyboardInterrupt):
                raise
            return PluginInfo(**common, ok=False, error=_format_exc(exc))
        error = None
        if not (isinstance(obj, type) and issubclass(obj, base)):
            error = f"{ep.value} is not a subclass of sparsectl.{base.__name__}"
        elif inspect.isabstract(obj):
            missing = ", ".join(sorted(getattr(obj, "__abstractmethods__", ())))
            error = f"{ep.value} does not implement sparsectl.{base.__name__}'s {missing}"
        else:
            try:
                declared = plugin_name(obj)
                if declared != ep.name:
                    error = (
                        f"entry point name {ep.name!r} differs from {ep.value}.Config.type "
                        f'{declared!r}; register it as `{declared} = "{ep.value}"`'
                    )
            except TypeError as exc:
                error = str(exc)
        return PluginInfo(
            **common, ok=error is None, error=error, cls=obj if error is None else None
        )

    def names(self, group: str) -> list[str]:
        """Names of the installed plugins of a group (from the metadata: imports nothing)."""
        with self._lock:
            return sorted({ep.name for ep in self._entry_points_of(resolve_group(group))})

    def get(self, group: str, name: str) -> type[Plugin[Any]]:
        """The class registered as ``name`` in ``group``; PluginError says why when absent."""
        infos = self.named(group, name)
        ok = [i for i in infos if i.ok]
        if ok:
            assert ok[0].cls is not None
            return ok[0].cls
        if infos:
            info = infos[0]
            raise PluginError(
                f"plugin {name!r} ({resolve_group(group)}) from {info.distribution} "
                f"{info.version} failed to load: {info.error}"
            )
        known = ", ".join(self.names(group)) or "none installed"
        raise PluginError(f"{name!r} is not a known {resolve_group(group)} plugin (known: {known})")


def _reject_duplicates(infos: list[PluginInfo]) -> list[PluginInfo]:
    by_name: dict[str, list[PluginInfo]] = {}
    for info in infos:
        by_name.setdefault(info.name, []).append(info)
    out: list[PluginInfo] = []
    for name, group_infos in by_name.items():
        if len(group_infos) == 1:
            out.extend(group_infos)
            continue
        who = " and ".join(f"{i.distribution} {i.version} ({i.value})" for i in group_infos)
        error = f"the name {name!r} is registered twice in {group_infos[0].group}: by {who}"
        out.extend(
            PluginInfo(
                group=i.group,
                name=i.name,
                distribution=i.distribution,
                version=i.version,
                value=i.value,
                ok=False,
                error=error,
            )
            for i in group_infos
        )
    return out


registry = Registry()
"""The process-wide registry over the installed distributions."""


def build(group: str, config: Any = None, /, **context: Any) -> Any:
    """Build a plugin instance from a config mapping or model.

    >>> emb = build("embedders", {"type": "pca"})          # doctest: +SKIP

    The instance is not opened: use it as a context manager, or call ``open()``/``close()``.
    """
    from pydantic import BaseModel

    from sparsectl.plugin import PluginConfig

    if isinstance(config, PluginConfig):
        name = config.type
        cls = registry.get(group, name)
        model = (
            config
            if isinstance(config, cls.Config)
            else cls.Config.model_validate(config.model_dump())
        )
    else:
        if isinstance(config, BaseModel):
            config = config.model_dump()
        if not isinstance(config, dict) or "type" not in config:
            raise PluginError(f"a {resolve_group(group)} config needs a `type` key, got {config!r}")
        cls = registry.get(group, str(config["type"]))
        model = cls.Config.model_validate(config)
    return cls.from_config(model, **context)
