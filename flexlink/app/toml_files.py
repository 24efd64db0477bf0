"""TOML files of settings: read with ``tomllib``, written with ``tomli_w``.

A file's tables mirror ``Config.to_dict()``: top-level ``set``, ``dt``, ``method``, and the tables
``[params]``, ``[newton]``, ``[task1]``, ``[task1_compare]``, ``[task2]``, ``[tracking]``, ``[mpc]``,
``[animation]``. Each setting read carries its source, ``FILE: [table] key``, so that a bad value is named
by the file and the key.
"""

import math
import pathlib
import tomllib

import tomli_w

from dynamics import PARAM_NAMES
from flexlink.app.provenance import plain
from flexlink.base.errors import InputError


def read_toml(path, source=None):
    """The settings of a TOML file as ``[(dotted.path, value, source)]``, a new ``set`` first, then in file
    order. Raises ``InputError`` when the file cannot be read or parsed, naming the file."""
    path = pathlib.Path(path)
    source = source or str(path)
    try:
        data = tomllib.loads(path.read_text())
    except OSError as err:
        raise InputError(f"{source}: cannot read the file ({err.strerror or err})") from None
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as err:
        raise InputError(f"{source}: not valid TOML ({err})") from None
    items = []
    for key, value in data.items():
        if isinstance(value, dict):
            for sub, v in value.items():
                if isinstance(v, dict):
                    raise InputError(f"{path}: [{key}] {sub}: nested tables are not settings")
                items.append((f"{key}.{sub}", v, f"{path}: [{key}] {sub}"))
        else:
            items.append((key, value, f"{path}: {key}"))
    # a new set must come first, so that [params] overrides apply to it
    return sorted(items, key=lambda item: item[0] != "set")


def toml_text(settings):
    """A TOML file of ``settings`` ``{dotted.path: value}`` in the tables of the configuration, which
    ``read_toml`` reads back to the same values (``None`` is left out: an absent key is the default)."""
    document = {}
    for path, value in settings.items():
        if value is None:
            continue
        value = plain(value)
        for number in (value if isinstance(value, list) else [value]):
            if isinstance(number, float) and not math.isfinite(number):
                raise InputError(f"a TOML file of settings cannot hold the number {number!r} ({path})")
        section, _, key = path.rpartition(".")
        (document.setdefault(section, {}) if section else document)[key] = value
    top = {k: v for k, v in document.items() if not isinstance(v, dict)}  # tables after the plain keys
    try:
        return tomli_w.dumps({**top, **{k: v for k, v in document.items() if isinstance(v, dict)}})
    except TypeError as err:
        raise InputError(f"a TOML file cannot hold these settings ({err})") from None


def read_params_file(path, source="--params"):
    """``[("params.<field>", value, source)]`` of a parameter file: the fields at the top or in ``[params]``."""
    items = []
    for key, value, where in read_toml(path, source=f"{source} {path}"):
        field = key.split(".", 1)[1] if key.startswith("params.") else key
        if field not in PARAM_NAMES:
            raise InputError(f"{where}: unknown parameter {field!r}; the fields are {', '.join(PARAM_NAMES)}")
        items.append((f"params.{field}", value, where))
    return items
