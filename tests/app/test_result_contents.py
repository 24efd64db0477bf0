"""Result files that read cleanly but do not hold what the configuration implies: each is named in one line
(the file and the array) and recomputed; the content fingerprint covers every array."""

import io

import numpy as np
import pytest

import dynamics
from flexlink.app import config, optimal_trajectory, pipeline, results_io
from flexlink.base.files import atomic_write

T = 2.0  # 400 samples
CFG = config.build([("task2.T", T, "test")])


def arrays(path):
    with np.load(path) as npz:
        return {k: npz[k] for k in npz.files}


def write(path, data):
    atomic_write(path, lambda fh: np.savez(fh, **data))


def rollout(x0, u):
    x = np.empty((len(u) + 1, 4))
    x[0] = x0
    for k, v in enumerate(u):
        x[k + 1] = dynamics.step(x[k], v)
    return x


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    """The bytes of valid Task 2, 3 and 4 results for CFG."""
    root = tmp_path_factory.mktemp("good")
    for task in ("task3", "task4"):
        pipeline.ensure_tracking(CFG, task, root, log=lambda line: None)
    return {task: pipeline.result_path(CFG, task, root).read_bytes() for task in ("task2", "task3", "task4")}


def other_u(d, refresh_J=False):
    """Another input with its exact rollout (a consistent file, not the optimum); optionally its own J."""
    u = d["u"] + 0.05 * np.sin(np.arange(len(d["u"])) / 40)
    d["u"], d["x"] = u, rollout(d["x"][0], u)
    if refresh_J:
        cost = optimal_trajectory.build_problem(CFG, "task2")[0]
        d["cost_history"] = np.append(d["cost_history"][:-1], cost.total(d["x"], d["u"]))


def halve(d):
    n = len(d["t"]) // 2
    d["t"], d["x"], d["u"], d["x_ref"], d["u_ref"] = d["t"][:n], d["x"][:n], d["u"][: n - 1], d["x_ref"][:n], \
        d["u_ref"][:n]


TRAJECTORY = {  # damage of a Task 2 file -> what the line must name
    "t doubled": (lambda d: d.update(t=2 * d["t"]), "t is not dt * arange(N)"),
    "t reversed": (lambda d: d.update(t=d["t"][::-1].copy()), "t is not dt * arange(N)"),
    "half the samples, consistent": (halve, "holds 200 samples, not the 400 of T = 2 s"),
    "another u with its exact rollout": (other_u, "stores J = "),
    "another u, its rollout and its J": (lambda d: other_u(d, True), "u is not an optimum: ||du|| = "),
    "another reference": (lambda d: d.update(x_ref=d["x_ref"] * 1.01), "x_ref is not the configuration's"),
    "other weights in the arrays": (lambda d: d.update(Q=2 * d["Q"]), "Q is not the configuration's"),
}


@pytest.mark.parametrize("kind", sorted(TRAJECTORY))
def test_a_consistent_but_wrong_nominal_is_named_and_recomputed(kind, files, tmp_path):
    damage, expected = TRAJECTORY[kind]
    path = pipeline.result_path(CFG, "task2", tmp_path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_bytes(files["task2"])
    data = arrays(path)
    damage(data)
    write(path, data)
    assert pipeline.read(CFG, "task2", tmp_path).reason.startswith(f"{path}: {expected}")
    lines = []
    nominal = pipeline.ensure_nominal(CFG, tmp_path, log=lines.append)
    assert len(lines) == 1 and lines[0].startswith(f"recomputing Task 2's optimum: {path}: {expected}"), lines
    assert pipeline.read(CFG, "task2", tmp_path).reason is None and nominal.x.shape == (400, 4)


def shifted_t(d):
    d["t"] = d["t"] + 100.0


def moved_x_opt(d):
    d["x_opt"] = d["x_opt"].copy()
    d["x_opt"][1:, 0] += 0.3


TRACKING = {  # (task, damage, what the line names)
    "t shifted": ("task3", shifted_t, "t is not the nominal's"),
    "x_opt moved": ("task3", moved_x_opt, "x_opt is not the nominal's"),
    "u_opt scaled": ("task3", lambda d: d.update(u_opt=1.01 * d["u_opt"]), "u_opt is not the nominal's"),
    "another u_max": ("task4", lambda d: d.update(u_max=np.array(17.0)), "u_max = 17.0 is not the configuration's"),
    "another horizon": ("task4", lambda d: d.update(horizon=np.array(5)), "horizon = 5 is not the configuration's"),
    "a smaller max_error": ("task4", lambda d: d.update(max_error=np.array(0.1)), "stores max_error = 0.1, but"),
    "another status": ("task3", lambda d: d.update(status=np.array("settled" if str(d["status"]) == "not_settled"
                                                                  else "not_settled")), "stores status = '"),
}


@pytest.mark.parametrize("kind", sorted(TRACKING))
def test_a_consistent_but_wrong_closed_loop_is_named_and_recomputed(kind, files, tmp_path):
    task, damage, expected = TRACKING[kind]
    for name in ("task2", task):
        path = pipeline.result_path(CFG, name, tmp_path)
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_bytes(files[name])
    data = arrays(path)
    damage(data)
    write(path, data)
    nominal = pipeline.ensure_nominal(CFG, tmp_path, log=lambda line: None)
    assert pipeline.read(CFG, task, tmp_path, nominal).reason.startswith(f"{path}: {expected}")
    lines = []
    pipeline.ensure_tracking(CFG, task, tmp_path, log=lines.append)
    label = {"task3": "Task 3's closed loop", "task4": "Task 4's closed loop"}[task]
    assert len(lines) == 1 and lines[0].startswith(f"recomputing {label}: {path}: {expected}"), lines
    assert pipeline.read(CFG, task, tmp_path, nominal).reason is None


def test_the_content_fingerprint_covers_every_array_but_the_times_and_the_code_record(files):
    data = arrays(io.BytesIO(files["task2"]))
    base = results_io.content_fingerprint(data)
    assert results_io.content_fingerprint(dict(data)) == base
    left_out = []
    for key in data:
        changed = dict(data)
        value = np.asarray(data[key])
        changed[key] = np.array(str(value) + "!") if value.dtype.kind == "U" else value + 1
        if results_io.content_fingerprint(changed) == base:
            left_out.append(key)
    # a result computed again to the same numbers keeps what was computed from it valid
    assert sorted(left_out) == ["code", "setup_time_s", "solve_time_s", "wall_time_s"], left_out
