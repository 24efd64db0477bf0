"""The frozen, validated configuration of one run, and how it is built.

A run's configuration is built in three layers (``build``):

1. the defaults: those of the settings classes (``settings``), which take the constants of the modules that
   own them; no default is typed twice;
2. an optional TOML file (``--config FILE.toml``, ``toml_files``), whose tables mirror ``Config.to_dict()``;
3. the command-line flags.

Each layer is validated as it is applied (each field by its declared check, ``schema``): a bad value raises
``errors.InputError`` naming where it came from (the flag or the file and key), the field and the value; the
checks across fields follow once the configuration is complete (``Config.check``).

Each task reads a *slice* of the configuration (``Config.slice(task)``): what its results depend on,
upstream tasks included. A result file stores its slice and the slice's fingerprint (``provenance``); a
reader reuses the file only when the stored slice equals the one the run needs. A configuration whose slice
differs from the default one writes under a sub-folder named after the settings that differ
(``Config.tag(task)``, ``tags``), so that runs with other settings never overwrite the default results.

This module is the configuration's public face: the names of ``settings``, ``provenance``, ``tags`` and
``toml_files`` that the rest of the project uses are importable from here.
"""

import dataclasses
import functools
import math
import numbers
import pathlib

from cost import tracking_weights
from dynamics import DT, METHODS, PARAM_NAMES, PARAMETER_SETS, Params
from equilibrium import equilibria
from flexlink.app import tags
from flexlink.app.limits import GIF_MAX_DELAY_S
from flexlink.app.provenance import canonical_json, diff, fingerprint, first_difference, lookup, plain, short
from flexlink.app.schema import Choice, Real
from flexlink.app.settings import (
    ESTIMATORS,
    REPORT_PERTURBATIONS,
    SECTIONS,
    SOURCES,
    AnimationSettings,
    Case,
    MPCSettings,
    NewtonSettings,
    TrackingSettings,
)
from flexlink.app.tags import MAX_TAG
from flexlink.app.toml_files import read_params_file, read_toml, toml_text
from flexlink.base.errors import InputError
from flexlink.solvers.newton import HESSIANS
from flexlink.solvers.nmpc import SQP_ITERATIONS

__all__ = [
    "AnimationSettings", "Case", "Config", "DEFAULT", "ESTIMATORS", "HESSIANS", "MAX_TAG", "MPCSettings",
    "NewtonSettings", "REPORT_PERTURBATIONS", "SOURCES", "TASKS", "TrackingSettings", "U_BOUNDS_SET1", "apply",
    "build", "canonical_json", "fingerprint", "first_difference", "lookup", "plain", "read_params_file",
    "read_toml", "short", "toml_text",
]

TASKS = ("task1", "task1_compare", "task2", "task3", "task4", "task5")
U_BOUNDS_SET1 = (-1.5, 15.0)  # the report's torque bounds for Set 1 [N m]; scaled with u_eq2 for other sets
MAX_SAMPLES = 1e15  # T / dt beyond this is no horizon (limits.check refuses far fewer, by memory)
PARAM_MAX = 1e6  # the largest value of a parameter (kg, m, kg m^2, N m s/rad, N m/rad, m/s^2)
_PARAM = Real(high=PARAM_MAX, why="a larger one overflows the model's terms")
_DT = Real(0.0, low_open=True)
_METHOD = Choice(METHODS)


def _set_number(value):
    """A parameter set's number: an integer (not a bool, not 2.0) among ``PARAMETER_SETS``."""
    if isinstance(value, bool) or not isinstance(value, numbers.Integral):
        raise InputError(f"set must be an integer, one of {', '.join(map(str, sorted(PARAMETER_SETS)))}, "
                         f"got {value!r}")
    return Choice(tuple(sorted(PARAMETER_SETS)))("set", value)


def _task1_compare():
    return Case("step", T=10.0, Q=(100.0, 100.0, 0.1, 0.1), R=0.1)


@dataclasses.dataclass(frozen=True)
class Config:
    """The configuration of one run. Build it with ``build``; every field is validated."""

    param_set: int = 1
    params: Params = None  # None: PARAMETER_SETS[param_set]
    dt: float = DT  # [s]
    method: str = "euler"
    newton: NewtonSettings = dataclasses.field(default_factory=NewtonSettings)
    task1: Case = dataclasses.field(default_factory=lambda: Case("step"))
    task1_compare: Case = dataclasses.field(default_factory=_task1_compare)
    task2: Case = dataclasses.field(default_factory=lambda: Case("smooth"))
    tracking: TrackingSettings = dataclasses.field(default_factory=TrackingSettings)
    mpc: MPCSettings = dataclasses.field(default_factory=MPCSettings)
    animation: AnimationSettings = dataclasses.field(default_factory=AnimationSettings)
    # where each setting that is not a default came from ({dotted.path: "--horizon" or "FILE: [mpc] horizon"}),
    # so that a check across fields names it (``named``); not part of any slice or comparison
    sources: dict = dataclasses.field(default_factory=dict, compare=False, repr=False)

    def __post_init__(self):
        _set_number(self.param_set)
        if self.params is None:
            object.__setattr__(self, "params", PARAMETER_SETS[self.param_set])
        elif not isinstance(self.params, Params):
            raise InputError(f"params must be a dynamics.Params, got {type(self.params).__name__}")
        object.__setattr__(self, "dt", _DT("dt", self.dt))
        _METHOD("method", self.method)
        for name, tracker in (("tracking", "tvlqr"), ("mpc", "mpc")):  # weights left None: the set's defaults
            section, (Q, R) = getattr(self, name), tracking_weights(self.param_set, tracker)
            object.__setattr__(self, name, dataclasses.replace(section, Q=Q if section.Q is None else section.Q,
                                                               R=R if section.R is None else section.R))

    def check(self):
        """The checks across fields, once every layer is applied (``build`` calls it); returns ``self``."""
        for name in ("task1", "task1_compare", "task2"):
            T = self.case(name).T
            samples = T / self.dt
            if not samples < MAX_SAMPLES:  # (an overflow too) the memory check names the largest T that fits
                raise InputError(f"T / dt = {T:g} s / {self.dt:g} s is more than {MAX_SAMPLES:.0e} samples",
                                 field=(f"{name}.T", "dt"))
            if round(samples) < 2:
                raise InputError(f"T must hold at least two samples of dt = {self.dt:g} s, got T = {T:g}",
                                 field=(f"{name}.T", "dt"))
        self._check_windows()
        self._check_animation()
        u_min, u_max = self.torque_bounds()
        if not u_min < u_max:
            given = [name for name in ("u_min", "u_max") if getattr(self.mpc, name) is not None]
            default = "" if len(given) == 2 else (f" (the default {'u_max' if given == ['u_min'] else 'u_min'} "
                                                  f"of these parameters)")
            raise InputError(f"u_min must be below u_max, got {u_min:g} >= {u_max:g}{default}",
                             field=f"mpc.{given[-1]}")
        if self.mpc.kind == "ltv" and self.mpc.sqp_iterations != SQP_ITERATIONS:
            raise InputError(f"sqp_iterations = {self.mpc.sqp_iterations} needs mpc.kind = nonlinear: the LTV MPC "
                             "solves one QP a step", field="mpc.sqp_iterations")
        return self

    def _check_windows(self):
        """Each smooth reference's transition window lies inside its horizon (a short T has no room)."""
        for name in ("task1", "task1_compare", "task2"):
            case = self.case(name)
            if case.reference != "smooth":
                continue
            t_final = (round(case.T / self.dt) - 1) * self.dt
            a, b = case.transition
            if not 0 <= a < b <= t_final:
                fields = (f"{name}.T", f"{name}.window")
                raise InputError(f"T = {case.T:g} s ends at t = {t_final:g} s, before the end of the transition "
                                 f"window [{a:g}, {b:g}] s: choose a longer T or a window inside [0, {t_final:g}] s",
                                 field=fields)

    def _check_animation(self):
        """The GIF's frames are whole centiseconds of at most ``GIF_MAX_DELAY_S`` each."""
        a = self.animation
        if a.skip is None or a.fps is not None:
            return
        if 100 * a.skip * self.dt < 1 - 1e-9:
            raise InputError(f"skip = {a.skip} gives frames of {a.skip * self.dt:g} s, shorter than the "
                             f"0.01 s a GIF can show; choose skip >= {math.ceil(0.01 / self.dt - 1e-9)} or an fps",
                             field="animation.skip")
        if a.skip * self.dt > GIF_MAX_DELAY_S:
            raise InputError(f"skip = {a.skip} gives frames of {a.skip * self.dt:g} s, longer than the "
                             f"{GIF_MAX_DELAY_S:g} s a GIF frame can last; the largest skip is "
                             f"{int(GIF_MAX_DELAY_S / self.dt)}", field="animation.skip")

    def named(self, err):
        """``err`` (an ``InputError`` of a check) starting with where the values of its fields that were given
        came from, the flags or the files and keys (``sources``: ``--T`` when only T was given, though dt
        matters too); unchanged when it names its source already or every field is a default (then the command
        line names every flag of its fields, ``cli.message``)."""
        fields = (err.field,) if isinstance(err.field, str) else (err.field or ())
        given = list(dict.fromkeys(self.sources[f] for f in fields if f in self.sources))
        if err.source is not None or not given:
            return err
        return InputError(f"{', '.join(given)}: {err}", field=err.field, source=given[0])

    def torque_bounds(self):
        """Task 4's torque bounds ``(u_min, u_max)`` [N m]: the configured ones, or the report's Set 1
        bounds ``U_BOUNDS_SET1`` scaled with ``u_eq2`` of the parameters."""
        return _torque_bounds(self.params, self.mpc.u_min, self.mpc.u_max)

    # ---- views -----------------------------------------------------------

    def case(self, task):
        """The trajectory problem of ``"task1"``, ``"task1_compare"`` or ``"task2"``."""
        return getattr(self, task)

    def to_dict(self):
        """Plain nested dict (JSON and TOML friendly) of the whole configuration."""
        out = {"set": self.param_set, "params": dict(zip(PARAM_NAMES, self.params.as_array().tolist())),
               "dt": self.dt, "method": self.method}
        for name in ("newton", "task1", "task1_compare", "task2", "tracking", "mpc", "animation"):
            out[name] = plain(dataclasses.asdict(getattr(self, name)))
        return out

    def slice(self, task):
        """The part of the configuration that ``task``'s results depend on, as a plain dict."""
        full = self.to_dict()
        common = {k: full[k] for k in ("set", "params", "dt", "method")}
        if task in ("task1", "task1_compare", "task2"):
            return {**common, "newton": full["newton"], task: full[task]}
        upstream = {**common, "newton": full["newton"], "task2": full["task2"], "tracking": full["tracking"]}
        if task == "task3":
            return upstream
        if task == "task4":
            return {**upstream, "mpc": full["mpc"]}
        if task == "task5":
            source = self.slice(self.animation.source)
            return {**source, "animation": full["animation"]}
        if task == "all":  # the studies and the report: every setting a task uses (the GIF's aside)
            return {k: v for k, v in full.items() if k != "animation"}
        raise InputError(f"task must be one of {', '.join(TASKS)}, got {task!r}")

    def fingerprint(self, task):
        """A short hash of ``slice(task)``: equal slices give equal fingerprints."""
        return fingerprint(self.slice(task))

    def differences(self, task, other=None):
        """``[(dotted.key, value)]`` where ``slice(task)`` differs from that of ``other``.

        The default ``other`` is the default configuration of the same parameter set, so that
        ``set = 2`` is one difference and only the parameter values overridden on top of the set
        are others.
        """
        if other is None:  # the set's defaults (its weights included), with the default set's number
            other = dataclasses.replace(Config(param_set=self.param_set), param_set=DEFAULT.param_set)
        extra = []
        if task == "task5" and self.animation.source != other.animation.source:
            # compare the source's own settings with the defaults of that source; the source is one difference
            extra = [("animation.source", self.animation.source)]
            other = dataclasses.replace(other, animation=dataclasses.replace(other.animation,
                                                                             source=self.animation.source))
        return sorted(diff(self.slice(task), other.slice(task)) + extra)

    def tag(self, task):
        """The sub-folder of ``task``'s results and figures: ``""`` for the default slice, else the
        differing settings, sorted, as ``label-value`` joined by ``_`` (e.g. ``set-2_terminal-dare``)."""
        return tags.tag(task, self.differences(task), self.slice(task))

    def described(self, task, skip=()):
        """The settings of ``task``'s slice that differ from the defaults, for a figure's title: ``"set 2,
        k = 0.8"`` (``""`` for the defaults); keys in ``skip`` are left out."""
        return tags.described(task, self.differences(task), skip)

    def folder(self, root, task, name=None):
        """``root/name/tag`` (figures) or ``root/tag`` (results, ``name=None``)."""
        folder = pathlib.Path(root) if name is None else pathlib.Path(root) / name
        tag = self.tag(task)
        return folder / tag if tag else folder


@functools.lru_cache(maxsize=64)
def _torque_bounds(params, u_min, u_max):
    if u_min is None or u_max is None:
        scale = equilibria(params)[1][1] / equilibria(PARAMETER_SETS[1])[1][1]
        u_min = U_BOUNDS_SET1[0] * scale if u_min is None else u_min
        u_max = U_BOUNDS_SET1[1] * scale if u_max is None else u_max
    return float(u_min), float(u_max)


DEFAULT = Config()

_TOP = {"set": "param_set", "dt": "dt", "method": "method"}


def apply(config, path, value, source):
    """``config`` with the dotted ``path`` (e.g. ``"mpc.horizon"``, ``"params.k"``, ``"set"``) set to ``value``.

    ``source`` names where the value came from (a flag or ``FILE.toml [mpc] horizon``); a bad path or
    value raises ``InputError`` that starts with it.
    """
    try:
        return _apply(config, path, value)
    except InputError as err:
        raise InputError(f"{source}: {err}", field=path, source=source) from None


def _apply(config, path, value):
    parts = path.split(".")
    if len(parts) == 1 and parts[0] in _TOP:
        field = _TOP[parts[0]]
        if field == "param_set":
            # a new set replaces the parameter values too (overrides are applied after it)
            _set_number(value)
            return dataclasses.replace(config, param_set=value, params=PARAMETER_SETS[value],
                                       tracking=_follow(config.tracking, config.param_set, "tvlqr"),
                                       mpc=_follow(config.mpc, config.param_set, "mpc"))
        return dataclasses.replace(config, **{field: value})
    if parts[0] == "params" and len(parts) == 2:
        if parts[1] not in PARAM_NAMES:
            raise InputError(f"unknown parameter {parts[1]!r}; the fields are {', '.join(PARAM_NAMES)}")
        if not isinstance(value, bool) and isinstance(value, (int, float)) and math.isfinite(value):
            _PARAM(f"Params.{parts[1]}", value)  # Params checks the sign and the type
        try:
            params = dataclasses.replace(config.params, **{parts[1]: value})
        except ValueError as err:  # Params validates its fields
            raise InputError(str(err)) from None
        return dataclasses.replace(config, params=params)
    if parts[0] in SECTIONS and len(parts) == 2:
        section = getattr(config, parts[0])
        keys = [f.name for f in dataclasses.fields(section)]
        if parts[1] not in keys:
            raise InputError(f"unknown key {parts[1]!r} in [{parts[0]}]; the keys are {', '.join(keys)}")
        if isinstance(value, list):
            value = tuple(value)
        try:
            section = dataclasses.replace(section, **{parts[1]: value})
        except InputError as err:
            raise InputError(f"{parts[0]}.{err}" if not str(err).startswith(parts[0]) else str(err)) from None
        return dataclasses.replace(config, **{parts[0]: section})
    raise InputError(f"unknown setting {path!r}")


def _follow(section, param_set, tracker):
    """``section`` with the weights that are ``param_set``'s defaults set to ``None``: a new set gets its own."""
    Q, R = tracking_weights(param_set, tracker)
    return dataclasses.replace(section, Q=None if section.Q == Q else section.Q,
                               R=None if section.R == R else section.R)


def build(settings=(), toml=None, base=None):
    """The configuration: ``base`` (default: the defaults), then the TOML file ``toml``, then ``settings``.

    ``settings`` is a sequence of ``(dotted.path, value, source)``. Raises ``InputError``.
    """
    config = DEFAULT if base is None else base
    layered = (read_toml(toml) if toml is not None else []) + list(settings)
    sources = dict(config.sources)
    # a set given anywhere resets the parameter values: apply sets first, then everything else in order
    for path, value, source in sorted(layered, key=lambda item: item[0] != "set"):
        config = apply(config, path, value, source)
        sources[path] = source
    config = dataclasses.replace(config, sources=sources)
    try:
        return config.check()
    except InputError as err:
        raise config.named(err) from None
