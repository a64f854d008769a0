"""Name → implementation registries (planners, controllers, estimators, rigs), with entry-point plug-ins.

A registry maps a name to a factory, given directly or lazily as ``"module:attribute"`` so that
heavy optional back-ends (OMPL, CasADi) are imported only when used. Third-party packages plug
in through the entry-point group of the registry (``cellgrip.planners``,
``cellgrip.controllers``, ``cellgrip.estimators``, ``cellgrip.rigs``; see ``docs/plugins.md``)
without editing cellgrip.
"""

from __future__ import annotations

import importlib
from importlib.metadata import entry_points
from typing import Any, Callable

from .errors import OptionError


class Registry:
    """A registry of factories found by name.

    Parameters
    ----------
    kind
        What it holds, for messages (``"planner"``).
    group
        Entry-point group scanned once on first lookup.
    """

    def __init__(self, kind: str, group: str):
        self.kind = kind
        self.group = group
        self._items: dict[str, Callable[..., Any] | str] = {}
        self._scanned = False

    def register(self, name: str, factory: Callable[..., Any] | str | None = None):
        """Register ``factory`` under ``name``; usable as a decorator when ``factory`` is None."""
        if factory is None:
            def deco(obj):
                self._items[name] = obj
                return obj

            return deco
        self._items[name] = factory
        return factory

    def unregister(self, name: str) -> None:
        """Forget ``name`` (a plug-in registered at run time, e.g. by a test); no error if absent."""
        self._items.pop(name, None)

    def _scan(self) -> None:
        if self._scanned:
            return
        self._scanned = True
        for ep in entry_points(group=self.group):
            self._items.setdefault(ep.name, ep.value)

    def names(self) -> list[str]:
        """Registered names, sorted."""
        self._scan()
        return sorted(self._items)

    def get(self, name: str) -> Callable[..., Any]:
        """The factory registered as ``name``; :class:`OptionError` listing the valid names."""
        self._scan()
        if name not in self._items:
            raise OptionError(f"unknown {self.kind} {name!r}; available: {', '.join(self.names())}")
        item = self._items[name]
        if isinstance(item, str):
            module, _, attr = item.partition(":")
            item = getattr(importlib.import_module(module), attr)
            self._items[name] = item
        return item

    def create(self, name: str, *args, **kwargs) -> Any:
        """Instantiate the factory registered as ``name``."""
        return self.get(name)(*args, **kwargs)

    def settings(self, name: str) -> type:
        """The settings class (declared options, :mod:`cellgrip.options`) of ``name``.

        A component declares its options as a class attribute ``Settings``, a subclass of
        :class:`cellgrip.options.Settings`.
        """
        factory = self.get(name)
        settings = getattr(factory, "Settings", None)
        if settings is None:
            raise OptionError(f"{self.kind} {name!r} declares no options (no Settings attribute)")
        return settings
