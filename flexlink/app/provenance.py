"""Fingerprints and differences of configuration slices: what a result file stores of the settings that made
it, and how a reader compares them with the settings it needs.

A slice is a plain nested dict (``Config.slice``); its canonical JSON (sorted keys, exact floats) is what a
result file stores and what its fingerprint hashes.
"""

import hashlib
import json

import numpy as np


def plain(value):
    """Tuples to lists, numpy scalars to Python numbers (for JSON and comparisons)."""
    if isinstance(value, dict):
        return {k: plain(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [plain(v) for v in value]
    if isinstance(value, np.generic):
        return value.item()
    return value


def canonical_json(obj):
    """JSON with sorted keys and exact floats (``repr``), the form stored in result files."""
    return json.dumps(plain(obj), sort_keys=True, separators=(",", ":"))


def fingerprint(obj):
    """sha256 (16 hex digits) of the canonical JSON of ``obj``."""
    return hashlib.sha256(canonical_json(obj).encode()).hexdigest()[:16]


def diff(a, b, prefix=""):
    """``[(dotted.key, value in a)]`` wherever the nested dicts ``a`` and ``b`` differ, sorted by key."""
    out = []
    for key in sorted(set(a) | set(b)):
        va, vb = a.get(key), b.get(key)
        path = f"{prefix}{key}"
        if isinstance(va, dict) and isinstance(vb, dict):
            out.extend(diff(va, vb, path + "."))
        elif va != vb:
            out.append((path, va))
    return out


def lookup(d, path):
    """The value at the dotted ``path`` of a nested dict, or ``None``."""
    for part in path.split("."):
        if not isinstance(d, dict) or part not in d:
            return None
        d = d[part]
    return d


def first_difference(stored, needed):
    """``"key = stored, not needed"`` for the first key where two slices differ, or ``None``."""
    for path, value in diff(stored, needed):
        return f"{path} = {short(value)}, not {short(lookup(needed, path))}"
    return None


def short(value):
    """A number as short as ``:g`` when that is exact, else its full ``repr`` (tags must not merge values)."""
    if isinstance(value, float):
        text = f"{value:g}"
        return text if float(text) == value else repr(value)
    if isinstance(value, list):
        return "[" + ",".join(short(v) for v in value) + "]"
    return str(value)
