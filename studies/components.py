"""The components a user picks by name, one registry per role: the one map of role → registry that
the command line (``cellgrip options``) and the study harness share.

A registry (:class:`cellgrip.registry.Registry`) finds a component by name, built-in or plug-in
(entry points); every component declares its options as a ``Settings`` class
(:mod:`cellgrip.options`), which :func:`settings_of` returns. The registries are imported only
when a role is asked for (the planners' pulls in OMPL and CasADi).
"""

from __future__ import annotations

import importlib
from typing import Any, Mapping

from cellgrip.errors import OptionError

REGISTRIES = {
    "planner": ("planners", "REGISTRY"),
    "multi": ("planners", "MULTI"),
    "controller": ("cellgrip.control", "REGISTRY"),
    "estimator": ("cellgrip.estimation", "REGISTRY"),
    "rig": ("cellgrip.hardware", "REGISTRY"),
    "detector": ("cellgrip.vision", "REGISTRY"),
}
"""Role → (module, attribute) of its registry."""


def registry(role: str):
    """The :class:`~cellgrip.registry.Registry` of ``role`` (``"planner"``, ...)."""
    if role not in REGISTRIES:
        raise OptionError(f"unknown component kind {role!r}; choose from {', '.join(REGISTRIES)}")
    module, attr = REGISTRIES[role]
    return getattr(importlib.import_module(module), attr)


def settings_of(role: str, name: str):
    """The declared ``Settings`` class of the component ``role``/``name``.

    Raises
    ------
    OptionError
        Unknown role or name (listing the valid ones), or a component that declares no settings.
    """
    return registry(role).settings(name)


def check_options(role: str, name: str, options: Mapping[str, Any]) -> dict:
    """``options`` of the component ``role``/``name`` validated by its settings, in canonical form
    (the values as given, numbers coerced, tuples as lists).

    Raises
    ------
    OptionError
        Unknown component, unknown option or value out of range (the message names them).
    """
    options = dict(options)
    values = settings_of(role, name).from_mapping(options).to_dict()
    return {k: list(values[k]) if isinstance(values[k], tuple) else values[k] for k in options}


__all__ = ["REGISTRIES", "check_options", "registry", "settings_of"]
