"""Declared options: one way for every component to say what it accepts.

In the spirit of OMPL's ``ParamSet``, a planner, controller or estimator declares each of its
options once, as a field of a frozen settings dataclass built with :func:`option` (name with a
unit suffix, type, default, valid range, one-line doc). :class:`Settings` is the base of those
dataclasses: its ``__post_init__`` validates every field against its declaration, and
:meth:`Settings.from_mapping` turns a user's mapping into a settings object, refusing unknown
keys. Every failure is an :class:`~cellgrip.errors.OptionError` that names the component, the
option and its valid range. Tools (the CLI's ``cellgrip options``, the planner bench, the study
harness) ask a settings class what it accepts through :meth:`Settings.declared` instead of
keeping lists of their own.

Example::

    @dataclass(frozen=True)
    class MySettings(Settings):
        component = "planner myplanner"
        time_limit_s: float = option(1.0, "wall-clock budget, s", gt=0, le=3600)
        seed: int | None = option(None, "random seed", kind=int, ge=0, none_ok=True)

    MySettings.from_mapping({"time_limit_s": 0.5})
"""

from __future__ import annotations

import dataclasses
import math
import numbers
from dataclasses import dataclass
from typing import Any, Callable, ClassVar, Mapping

from .errors import OptionError

_KINDS = (float, int, bool, str, tuple, dict, object)


@dataclass(frozen=True)
class Declaration:
    """What one option accepts (see :func:`option`)."""

    kind: type
    doc: str
    gt: float | None = None
    ge: float | None = None
    lt: float | None = None
    le: float | None = None
    choices: tuple | None = None
    none_ok: bool = False
    length: int | None = None
    test: Callable[[Any], bool] | None = None
    valid: str | None = None

    def range_text(self) -> str:
        """The valid values in words: ``a number in (0, 3600]``, ``one of 4, 8, 16``, ..."""
        noun = {float: "a number", int: "an integer", bool: "true or false", str: "a string",
                tuple: "a list of numbers", dict: "a table"}.get(self.kind, "a value")
        if self.valid is not None:
            text = self.valid
        elif self.choices is not None:
            text = "one of " + ", ".join(map(str, self.choices))
        elif self.kind in (float, int) and (self.lt, self.le) == (None, None) and (self.gt, self.ge) != (None, None):
            text = f"{noun} > {self.gt:g}" if self.gt is not None else f"{noun} >= {self.ge:g}"
        elif self.kind in (float, int) and (self.gt, self.ge) == (None, None) and (self.lt, self.le) != (None, None):
            text = f"{noun} < {self.lt:g}" if self.lt is not None else f"{noun} <= {self.le:g}"
        elif self.kind in (float, int) and any(b is not None for b in (self.gt, self.ge, self.lt, self.le)):
            lo = f"({self.gt:g}" if self.gt is not None else (f"[{self.ge:g}" if self.ge is not None else "(-inf")
            hi = f"{self.lt:g})" if self.lt is not None else (f"{self.le:g}]" if self.le is not None else "inf)")
            text = f"{noun} in {lo}, {hi}"
        elif self.kind is tuple and self.length is not None:
            text = f"a list of {self.length} numbers"
        else:
            text = noun
        return text + (" or none" if self.none_ok else "")

    def check(self, owner: str, name: str, value: Any) -> Any:
        """``value`` coerced to the declared kind; :class:`OptionError` if it is not valid."""
        if value is None:
            if self.none_ok:
                return None
            raise self._error(owner, name, value)
        if self.test is not None:
            ok = bool(self.test(value))
        elif self.kind is float:
            ok = is_number(value)
            value = float(value) if ok else value
        elif self.kind is int:
            ok = is_integer(value)
            value = int(value) if ok else value
        elif self.kind is bool:
            ok = isinstance(value, bool)
        elif self.kind is str:
            ok = isinstance(value, str)
        elif self.kind is tuple:
            ok = isinstance(value, (list, tuple)) and all(is_number(v) for v in value)
            ok = ok and (self.length is None or len(value) == self.length)
            value = tuple(float(v) for v in value) if ok else value
        else:
            ok = isinstance(value, Mapping)
            value = dict(value) if ok else value
        if ok and self.choices is not None:
            ok = value in self.choices
        if ok and self.test is None and self.kind in (float, int):
            ok = ((self.gt is None or value > self.gt) and (self.ge is None or value >= self.ge)
                  and (self.lt is None or value < self.lt) and (self.le is None or value <= self.le))
        if ok and self.test is None and self.kind is tuple:
            ok = all((self.gt is None or v > self.gt) and (self.ge is None or v >= self.ge)
                     and (self.lt is None or v < self.lt) and (self.le is None or v <= self.le) for v in value)
        if not ok:
            raise self._error(owner, name, value)
        return value

    def _error(self, owner: str, name: str, value: Any) -> OptionError:
        return OptionError(f"{owner}: option {name} must be {self.range_text()}; got {value!r}")


def is_number(value: Any) -> bool:
    """Whether ``value`` is a finite real number (``bool`` is not; numpy scalars are)."""
    return isinstance(value, numbers.Real) and not isinstance(value, bool) and math.isfinite(value)


def is_integer(value: Any) -> bool:
    """Whether ``value`` is an integer (``bool`` is not; numpy integers are)."""
    return isinstance(value, numbers.Integral) and not isinstance(value, bool)


def option(default: Any, doc: str, *, kind: type | None = None, gt: float | None = None,
           ge: float | None = None, lt: float | None = None, le: float | None = None,
           choices: tuple | None = None, none_ok: bool = False, length: int | None = None,
           test: Callable[[Any], bool] | None = None, valid: str | None = None, omit_default: bool = False):
    """A dataclass field declaring one option.

    Parameters
    ----------
    default
        The default value (``None`` needs ``none_ok=True`` and an explicit ``kind``);
        :data:`dataclasses.MISSING` for a required option (with an explicit ``kind``).
    doc
        One line saying what the option does, with its unit.
    kind
        ``float``, ``int``, ``bool``, ``str``, ``tuple`` (of numbers), ``dict``, or ``object``
        (with ``test``); inferred from ``default`` when omitted.
    gt, ge, lt, le
        Bounds (exclusive / inclusive) for numbers, or for every element of a tuple.
    choices
        The allowed values.
    none_ok
        ``None`` is allowed (usually meaning "no limit" or "derived").
    length
        Required length of a tuple.
    test, valid
        For values no kind above describes (``"astar"`` or a list of waypoints): a predicate
        replacing the kind and range checks, and the words for the valid values (``valid`` is
        required with ``test``). The value is kept as given.
    omit_default
        :meth:`Settings.to_dict` leaves the option out while it holds its default (an option
        added later then leaves the records and hashes of everything that does not use it as
        they were).
    """
    if test is not None and valid is None:
        raise TypeError("option(test=...) needs valid=, the valid values in words")
    if default is dataclasses.MISSING and kind is None:
        raise TypeError("a required option (default MISSING) needs an explicit kind")
    if kind is None:
        if default is None:
            raise TypeError("option(None, ...) needs an explicit kind")
        kind = tuple if isinstance(default, (list, tuple)) else type(default)
    if kind not in _KINDS:
        raise TypeError(f"option kind must be one of {_KINDS}; got {kind!r}")
    decl = Declaration(kind, doc, gt, ge, lt, le, tuple(choices) if choices is not None else None, none_ok, length,
                       test, valid)
    meta = {"option": decl, "omit_default": bool(omit_default)}
    if default is dataclasses.MISSING:
        return dataclasses.field(metadata=meta)
    if isinstance(default, (dict, list)):
        frozen = tuple(default) if isinstance(default, list) else None
        if frozen is not None:
            return dataclasses.field(default=frozen, metadata=meta)
        return dataclasses.field(default_factory=lambda: dict(default), metadata=meta)
    return dataclasses.field(default=default, metadata=meta)


@dataclass(frozen=True)
class Settings:
    """Base class of settings dataclasses whose fields are declared with :func:`option`.

    Subclasses set the class attribute ``component`` (``"planner astar"``) used in messages, and
    may override :meth:`check` for rules that join several options.
    """

    component: ClassVar[str] = "settings"

    def __post_init__(self) -> None:
        for f in dataclasses.fields(self):
            decl = f.metadata.get("option")
            if decl is not None:
                object.__setattr__(self, f.name, decl.check(self.component, f.name, getattr(self, f.name)))
        self.check()

    def check(self) -> None:
        """Rules across options; raise :class:`OptionError` naming them. Default: none."""

    @classmethod
    def declared(cls) -> list[tuple[str, Any, Declaration]]:
        """``(name, default, declaration)`` of every declared option, in declaration order."""
        out = []
        for f in dataclasses.fields(cls):
            decl = f.metadata.get("option")
            if decl is None:
                continue
            if f.default is not dataclasses.MISSING:
                default = f.default
            elif f.default_factory is not dataclasses.MISSING:  # type: ignore[misc]
                default = f.default_factory()  # type: ignore[misc]
            else:
                default = dataclasses.MISSING  # required
            out.append((f.name, default, decl))
        return out

    @classmethod
    def names(cls) -> list[str]:
        """Names of the declared options."""
        return [name for name, _, _ in cls.declared()]

    @classmethod
    def from_mapping(cls, options: Mapping[str, Any] | None = None, **fixed: Any):
        """Settings from a user mapping; unknown keys raise :class:`OptionError` naming the valid ones.

        ``fixed`` are values the caller supplies (not user options), passed through unchecked
        for unknown-ness.
        """
        options = dict(options or {})
        valid = cls.names()
        unknown = sorted(set(options) - set(valid))
        if unknown:
            raise OptionError(f"{cls.component}: unknown option {unknown[0]!r}; valid options are {', '.join(valid)}")
        return cls(**fixed, **options)

    def to_dict(self) -> dict[str, Any]:
        """The declared options and their values (plain Python types); an option declared with
        ``omit_default`` only when it differs from its default."""
        return {name: getattr(self, name) for name in self.names() if name not in self._omitted()}

    def _omitted(self) -> set[str]:
        out = set()
        for f in dataclasses.fields(self):
            if f.metadata.get("omit_default") and f.default is not dataclasses.MISSING and getattr(self, f.name) == f.default:
                out.add(f.name)
        return out


@dataclass(frozen=True)
class NoOptions(Settings):
    """The settings of a component that takes no options."""

    component: ClassVar[str] = "component"


def options_table(settings_cls: type[Settings]) -> str:
    """The declared options of ``settings_cls`` as an aligned plain-text table (``(no options)``
    for a component that declares none)."""
    if not settings_cls.declared():
        return "(no options)"
    rows = [("option", "type", "default", "valid", "description")]
    for name, default, decl in settings_cls.declared():
        rows.append((name, decl.kind.__name__, "none" if default is None else default if isinstance(default, str) else repr(default),
                     decl.range_text(), decl.doc))
    widths = [max(len(r[i]) for r in rows) for i in range(4)]
    lines = ["  ".join(r[i].ljust(widths[i]) for i in range(4)) + "  " + r[4] for r in rows]
    lines.insert(1, "  ".join("-" * w for w in widths) + "  " + "-" * 11)
    return "\n".join(line.rstrip() for line in lines)


__all__ = ["Declaration", "NoOptions", "Settings", "is_integer", "is_number", "option", "options_table"]
