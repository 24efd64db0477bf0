"""The names of settings in folder tags and figure titles: ``terminal-dare``, ``set 2, k = 0.8``.

A run whose settings for a task differ from the defaults writes under a sub-folder named after those
settings (``Config.tag``); its figures' titles name them (``Config.described``). A task's own weights are
plain ``Q``, ``R``, ``QT``; upstream ones get a prefix (``tvlqr-Q`` in Task 4's tag).
"""

from flexlink.app.provenance import fingerprint, short

MAX_TAG = 80  # longest sub-folder name; longer ones are cut and end with a hash
_OWN = {"task1": "task1", "task1_compare": "task1_compare", "task2": "task2", "task3": "tracking", "task4": "mpc"}
_LABELS = {
    "set": "set", "dt": "dt", "method": "method", "newton.tol": "tol", "newton.max_iter": "max-iter",
    "newton.hessian": "hessian", "task1.T": "T", "task1_compare.T": "T-compare", "task2.T": "T",
    "task2.window": "window", "tracking.perturbation": "delta", "mpc.horizon": "horizon", "mpc.terminal": "terminal",
    "mpc.u_min": "u-min", "mpc.u_max": "u-max", "mpc.solver": "solver", "mpc.kind": "mpc",
}
_PREFIX = {"task1": "task1", "task1_compare": "compare", "task2": "nominal", "tracking": "tvlqr", "mpc": "mpc"}


def label(task, key, value, sep="-"):
    """The label of the setting ``key = value`` in ``task``'s tag (``sep="-"``) or title (``sep=" = "``)."""
    parts = key.split(".")
    if parts[0] == "params":
        name = parts[1]
    elif key in _LABELS:
        name = _LABELS[key]
    elif parts[-1] in ("Q", "R", "QT"):
        name = parts[-1] if parts[0] == _OWN.get(task) else f"{_PREFIX[parts[0]]}-{parts[-1]}"
    else:
        name = parts[-1].replace("_", "-")
    if value is True:
        return name
    text = short(value).strip("[]").replace(" ", "")
    return f"{name}{sep}{text}"


def tag(task, differences, config_slice):
    """The sub-folder name of ``task`` whose settings ``differences`` ``[(key, value)]`` differ from the
    defaults: ``""`` for none, else the labels sorted and joined by ``_``, cut at ``MAX_TAG`` characters and
    ended by the slice's fingerprint when longer."""
    text = "_".join(sorted(label(task, key, value) for key, value in differences))
    if len(text) > MAX_TAG:
        text = text[: MAX_TAG - 9].rstrip("_-,") + "_" + fingerprint(config_slice)[:8]
    return text


def described(task, differences, skip=()):
    """The settings ``differences`` for a figure's title: ``"set 2, k = 0.8"``; keys in ``skip`` left out."""
    items = [label(task, key, value, " = ") for key, value in differences if key not in skip]
    return ", ".join(item.replace("set = ", "set ") for item in sorted(items))
