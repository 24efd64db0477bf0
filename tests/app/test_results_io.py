"""Result files: every kind of damaged or foreign file is named in one line and recomputed."""

import io
import json
import zipfile

import numpy as np
import pytest

from flexlink.app import config, pipeline, results_io
from flexlink.base.files import atomic_write

T = 2.0  # 400 samples: a recomputation takes milliseconds
BASE = [("task2.T", T, "test")]
CFG = config.build(BASE)


@pytest.fixture(scope="module")
def good(tmp_path_factory):
    """The bytes of a valid Task 2 result for CFG."""
    root = tmp_path_factory.mktemp("good")
    pipeline.ensure_nominal(CFG, root, log=lambda line: None)
    return pipeline.result_path(CFG, "task2", root).read_bytes()


def arrays(blob):
    with np.load(io.BytesIO(blob)) as npz:
        return {k: npz[k] for k in npz.files}


def npz_bytes(data):
    buf = io.BytesIO()
    np.savez(buf, **data)
    return buf.getvalue()


def edit(**changes):
    def damage(blob):
        data = arrays(blob)
        for key, value in changes.items():
            if value is None:
                del data[key]
            else:
                data[key] = value(data) if callable(value) else value
        return npz_bytes(data)
    return damage


def stored_config(change):
    def value(data):
        c = json.loads(str(data["config"]))
        change(c)
        return np.array(config.canonical_json(c))
    return value


def nan_in_x(data):
    x = data["x"].copy()
    x[100, 2] = np.nan
    return x


def kicked_x(data):
    x = data["x"].copy()
    x[200:, 0] += 1e-3  # no longer the rollout of u
    return x


DAMAGE = {
    "cut short": lambda b: b[: len(b) // 2],
    "empty": lambda b: b"",
    "random bytes": lambda b: np.random.default_rng(0).bytes(len(b)),
    "a zip of another file": lambda b: _zip_of_text(),
    "a missing key (x)": edit(x=None),
    "a missing key (config)": edit(config=None),
    "no format version": edit(format_version=None),
    "an old format version": edit(format_version=np.array(1)),
    "another kind": edit(kind=np.array("mpc")),
    "a wrong shape of x": edit(x=lambda d: d["x"][:, :3]),
    "u of the wrong length": edit(u=lambda d: d["u"][:-5]),
    "t of the wrong length": edit(t=lambda d: d["t"][:-1]),
    "a NaN in x": edit(x=nan_in_x),
    "an Inf in u": edit(u=lambda d: np.where(np.arange(len(d["u"])) == 7, np.inf, d["u"])),
    "param_set stored as an array": edit(param_set=np.array([1])),
    "param_set stored as a string": edit(param_set=np.array("1")),
    "dt stored as an array": edit(dt=np.array([0.005])),
    "params with 11 entries": edit(params=lambda d: d["params"][:11]),
    "invalid params": edit(params=lambda d: -d["params"]),
    "x not a rollout of u": edit(x=kicked_x),
    "a status of max_iter": edit(status=np.array("max_iter")),
    "an unreadable configuration": edit(config=np.array("{not json")),
    "a configuration as an array": edit(config=lambda d: np.array([str(d["config"])])),
    "an object array (pickle)": lambda b: _pickled(b),
    "other parameter values (k)": edit(config=stored_config(lambda c: c["params"].update(k=0.6))),
    "other parameter values, params array too": edit(
        config=stored_config(lambda c: c["params"].update(k=0.6)),
        params=lambda d: np.where(np.arange(12) == 10, 0.6, d["params"])),
    "another parameter set": edit(config=stored_config(lambda c: c.update(set=2))),
    "other weights (Q)": edit(config=stored_config(lambda c: c["task2"].update(Q=[10.0, 10.0, 1.0, 1.0]))),
    "other weights (R)": edit(config=stored_config(lambda c: c["task2"].update(R=2.0))),
    "another reference window": edit(config=stored_config(lambda c: c["task2"].update(window=[0.5, 1.5]))),
    "another horizon": edit(config=stored_config(lambda c: c["task2"].update(T=3.0))),
    "another tolerance": edit(config=stored_config(lambda c: c["newton"].update(tol=1e-8))),
    "another Hessian": edit(config=stored_config(lambda c: c["newton"].update(hessian="exact"))),
    "another dt in the configuration": edit(config=stored_config(lambda c: c.update(dt=0.01))),
    "another method": edit(config=stored_config(lambda c: c.update(method="rk4"))),
    "dt disagreeing with the configuration": edit(dt=np.array(0.004)),
    "a source fingerprint": edit(source_fingerprint=np.array("0123456789abcdef")),
}


def _zip_of_text():
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w") as z:
        z.writestr("readme.txt", "not arrays")
    return buf.getvalue()


def _pickled(blob):
    data = arrays(blob)
    data["x"] = np.array([data["x"], "text"], dtype=object)
    buf = io.BytesIO()
    np.savez(buf, **data)
    return buf.getvalue()


@pytest.mark.parametrize("kind", sorted(DAMAGE))
def test_damaged_or_foreign_nominal_is_named_in_one_line_and_recomputed(kind, good, tmp_path):
    root = tmp_path / "results"
    path = pipeline.result_path(CFG, "task2", root)
    path.parent.mkdir(parents=True)
    path.write_bytes(DAMAGE[kind](good))
    log = []
    pipeline.ensure_tracking(CFG, "task3", root, log=log.append)  # what main_task3.py runs
    lines = [line for line in log if "recomputing" in line]
    assert len(lines) == 1, lines
    assert lines[0].startswith(f"recomputing Task 2's optimum: {path}: "), lines[0]
    assert results_io.read(path, "trajectory", CFG.slice("task2")).reason is None  # a valid file afterwards


def test_the_damage_matrix_covers_the_issue_list():
    needed = ["cut short", "random bytes", "a missing key (x)", "a wrong shape of x", "a NaN in x",
              "param_set stored as an array", "x not a rollout of u", "other parameter values (k)",
              "other weights (Q)", "another reference window"]
    assert set(needed) <= set(DAMAGE) and len(DAMAGE) >= 30


def test_a_directory_in_place_of_the_file_is_named(tmp_path):
    path = tmp_path / "task2.npz"
    path.mkdir()
    assert results_io.read(path, "trajectory", CFG.slice("task2")).reason == f"{path}: is not a file"


def test_an_edited_parameter_set_is_not_reused(good, tmp_path, monkeypatch):
    path = tmp_path / "task2.npz"
    path.write_bytes(good)
    assert results_io.read(path, "trajectory", CFG.slice("task2")).reason is None
    import dataclasses

    import dynamics

    edited = dict(dynamics.PARAMETER_SETS)
    edited[1] = dataclasses.replace(edited[1], k=0.6)  # as if someone edited Set 1 in dynamics.py
    monkeypatch.setattr(dynamics, "PARAMETER_SETS", edited)
    cfg = config.build(BASE, base=config.Config(params=edited[1]))
    reason = results_io.read(path, "trajectory", cfg.slice("task2")).reason
    assert reason == f"{path}: was made with params.k = 0.5, not 0.6"


def test_a_tracking_result_from_another_nominal_is_not_reused(tmp_path, capsys):
    root = tmp_path / "r"
    pipeline.ensure_tracking(CFG, "task3", root)
    nominal_path = pipeline.result_path(CFG, "task2", root)
    data = arrays(nominal_path.read_bytes())
    capsys.readouterr()
    pipeline.ensure_tracking(CFG, "task3", root)
    assert "recomputing" not in capsys.readouterr().out  # the same file: reused
    data["wall_time_s"] = np.array(99.0)  # another time of the same computation: the same source
    atomic_write(nominal_path, lambda fh: np.savez(fh, **data))
    pipeline.ensure_tracking(CFG, "task3", root)
    assert "recomputing" not in capsys.readouterr().out
    data["solve_time_s"] = np.array(98.0)
    data["iterations"] = data["iterations"] + 1  # any other array differs: another content fingerprint
    atomic_write(nominal_path, lambda fh: np.savez(fh, **data))
    pipeline.ensure_tracking(CFG, "task3", root)
    out = capsys.readouterr().out
    assert "recomputing Task 3's closed loop" in out and "another source result" in out
    data["u"] = data["u"] * (1 + 1e-12)
    data["x"] = results_io_rollout(data)
    atomic_write(nominal_path, lambda fh: np.savez(fh, **data))
    pipeline.ensure_tracking(CFG, "task3", root)
    out = capsys.readouterr().out
    assert "recomputing Task 3's closed loop" in out and "another source result" in out


def results_io_rollout(data):
    import dynamics

    x = np.empty_like(data["x"])
    x[0] = data["x"][0]
    for k, u in enumerate(data["u"]):
        x[k + 1] = dynamics.step(x[k], u)
    return x


def test_the_keys_that_save_adds_are_provenance_keys(good, tmp_path):
    """What ``save`` writes beside the arrays it is given is exactly ``PROVENANCE_KEYS`` (the basin's reuse
    strips them)."""
    data, spec = arrays(good), results_io.KINDS["trajectory"]
    given = {k: data[k] for k in list(spec.arrays) + list(spec.scalars) if k not in results_io.PROVENANCE_KEYS}
    path = results_io.save(tmp_path / "again.npz", "trajectory", CFG.slice("task2"), given,
                           source_fingerprint=str(data["source_fingerprint"]))
    assert set(arrays(path.read_bytes())) - set(given) == set(results_io.PROVENANCE_KEYS)
