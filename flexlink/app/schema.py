"""Settings declared as data: each field once, with its type, range, default, unit and meaning.

A settings class is a frozen dataclass deriving from ``Settings`` whose fields are made with ``setting``::

    @dataclasses.dataclass(frozen=True)
    class MPCSettings(Settings):
        horizon: int = setting(25, Integer(low=1), "steps", "the window's length")

``Settings.__post_init__`` runs every field's check (one generic routine): the check returns the value in
its normal form (a float for a ``Real``, a tuple for a ``Vector``, ...) or raises ``InputError`` naming the
field and the value. A class's own ``validate`` then checks what spans its fields (a window inside its
horizon, a number of noise values that fits the measurement). Values are validated here, where they enter;
the layers below trust them.

The declaration also serves the tools that need every field: the explorer's help texts (``doc``,
``unit``), and the tests that change each field in turn (``declared``).
"""

import dataclasses
import math
from typing import NamedTuple

import numpy as np

from flexlink.base.errors import InputError

NUMBER_TYPES = (int, float, np.integer, np.floating)


@dataclasses.dataclass(frozen=True)
class Real:
    """A finite number, optionally ``>= low`` (``> low`` with ``low_open``) and ``<= high`` (``why``: the
    reason for ``high``, said with a refusal)."""

    low: float = None
    low_open: bool = False
    high: float = None
    why: str = ""

    def __call__(self, name, value):
        if isinstance(value, bool) or not isinstance(value, NUMBER_TYPES):
            raise InputError(f"{name} must be a number, got {value!r}")
        value = float(value)
        if not math.isfinite(value):
            raise InputError(f"{name} must be finite, got {value!r}")
        if self.low is not None and (value <= self.low if self.low_open else value < self.low):
            raise InputError(f"{name} must be {'>' if self.low_open else '>='} {self.low:g}, got {value!r}")
        if self.high is not None and value > self.high:
            why = f" ({self.why})" if self.why else ""
            raise InputError(f"{name} must be <= {self.high:g}{why}, got {value!r}")
        return value


@dataclasses.dataclass(frozen=True)
class Integer:
    """An integer (not a bool, not ``2.0``) of at least ``low`` (and at most ``high``)."""

    low: int = 0
    high: int = None

    def __call__(self, name, value):
        if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
            raise InputError(f"{name} must be an integer, got {value!r}")
        if value < self.low:
            raise InputError(f"{name} must be at least {self.low}, got {value!r}")
        if self.high is not None and value > self.high:
            raise InputError(f"{name} must be at most {self.high}, got {value!r}")
        return int(value)


@dataclasses.dataclass(frozen=True)
class Choice:
    """One of ``choices``."""

    choices: tuple

    def __call__(self, name, value):
        if isinstance(value, bool) or value not in self.choices:
            raise InputError(f"{name} must be one of {', '.join(map(str, self.choices))}, got {value!r}")
        return value


@dataclasses.dataclass(frozen=True)
class Flag:
    """``True`` or ``False``."""

    def __call__(self, name, value):
        if not isinstance(value, (bool, np.bool_)):
            raise InputError(f"{name} must be true or false, got {value!r}")
        return bool(value)


@dataclasses.dataclass(frozen=True)
class Vector:
    """``size`` numbers, each a ``Real(low, low_open, high)``; stored as a tuple of floats."""

    size: int
    low: float = None
    low_open: bool = False
    high: float = None
    why: str = ""

    def __call__(self, name, value):
        if isinstance(value, (str, bytes)) or not hasattr(value, "__len__") or len(value) != self.size:
            raise InputError(f"{name} must be {self.size} numbers, got {value!r}")
        element = Real(self.low, self.low_open, self.high, self.why)
        return tuple(element(f"{name}[{i}]", v) for i, v in enumerate(value))


@dataclasses.dataclass(frozen=True)
class Optional:
    """``None`` (the default applies), or a value that passes ``check``."""

    check: object

    def __call__(self, name, value):
        return None if value is None else self.check(name, value)


@dataclasses.dataclass(frozen=True)
class Either:
    """One of the strings ``words``, or a value that passes ``check`` (a perturbation: "report" or 4 numbers)."""

    words: tuple
    check: object

    def __call__(self, name, value):
        if isinstance(value, str) and value in self.words:
            return value
        return self.check(name, value)


@dataclasses.dataclass(frozen=True)
class Sigmas:
    """One non-negative number or a list of them (noise levels, one per measured state or one for all); the
    count is checked against the measurement by the class (``TrackingSettings.validate``)."""

    high: float = None
    why: str = ""

    def __call__(self, name, value):
        if value is None:
            return None
        value = (value,) if isinstance(value, NUMBER_TYPES) else value
        if isinstance(value, (str, bytes)) or not hasattr(value, "__len__"):
            raise InputError(f"{name} must be one number or a list of numbers, got {value!r}")
        return Vector(len(value), low=0.0, high=self.high, why=self.why)(name, value)


def setting(default, check, unit="", doc=""):
    """A declared field: its default, its check (one of the classes above), its unit and what it means."""
    factory = {"default_factory": default} if callable(default) else {"default": default}
    return dataclasses.field(metadata={"check": check, "unit": unit, "doc": doc}, **factory)


class Field(NamedTuple):
    """One declared field of a settings class."""

    name: str
    default: object
    check: object
    unit: str
    doc: str


def declared(cls):
    """The declared fields of a settings class, in order."""
    out = []
    for f in dataclasses.fields(cls):
        if "check" in f.metadata:
            default = f.default if f.default is not dataclasses.MISSING else f.default_factory()
            out.append(Field(f.name, default, f.metadata["check"], f.metadata["unit"], f.metadata["doc"]))
    return out


class Settings:
    """Base of the frozen settings classes: every declared field checked and normalized on construction,
    then the class's own ``validate`` (checks that span its fields)."""

    def __post_init__(self):
        for field in declared(type(self)):
            object.__setattr__(self, field.name, field.check(field.name, getattr(self, field.name)))
        self.validate()

    def validate(self):
        """Checks across this class's fields (none by default)."""
