"""The basin maps: the plane of SPEC section 4, chunks that cover the grid, the same map on every pool (forked
children, a dask LocalCluster, a scheduler with workers started apart), a worker killed mid-map, the file
reused only when it fits, and each cell's status that of the task script run from that cell."""

import os
import pathlib
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

from conftest import short_config
from flexlink.app import cells, config, pipeline, regions, results_io
from flexlink.base import executor
from flexlink.base.errors import InputError

ROOT = pathlib.Path(__file__).resolve().parents[2]
DELTA = np.array(config.REPORT_PERTURBATIONS["task4"])
T_TINY = 4.0  # shorter than the settle window: every loop is settled or not settled, and cheap
KEYS = ("status", "last_window_error", "max_error")


def same_maps(a, b):
    """Every status and error array of two basins equal (``np.array_equal``)."""
    return all(np.array_equal(a.arrays[f"{k}_{name}"], b.arrays[f"{k}_{name}"])
               for k in regions.BASIN_CONTROLLERS for name in KEYS)


def test_the_default_plane_is_delta_and_the_direction_orthogonal_to_it_that_moves_th2_most():
    d1, d2 = regions.plane()
    length = np.linalg.norm(DELTA)
    assert np.allclose(d1, DELTA, rtol=1e-14) and np.isclose(np.linalg.norm(d2), length, rtol=1e-14)
    assert abs(d1 @ d2) < 1e-14
    # the largest th2 component of a unit vector orthogonal to delta is sqrt(1 - (e2 . delta/|delta|)^2)
    assert np.isclose(d2[1] / length, np.sqrt(1 - (DELTA[1] / length) ** 2), rtol=1e-13)
    v = np.random.default_rng(0).standard_normal((2000, 4))
    v -= np.outer(v @ DELTA, DELTA) / length ** 2
    assert (v[:, 1] / np.linalg.norm(v, axis=1)).max() <= d2[1] / length + 1e-15


def test_named_planes_and_refused_ones():
    d1, d2 = regions.plane(("th1", "dth1"))
    length = np.linalg.norm(DELTA)
    assert np.allclose(d1, [length, 0, 0, 0]) and np.allclose(d2, [0, 0, length, 0])
    with pytest.raises(InputError, match="--plane: th1 and th1 are parallel"):
        regions.plane(("th1", "th1"))
    with pytest.raises(InputError, match="--plane must be two of delta, th1, th2, dth1, dth2"):
        regions.plane(("th3", "th1"))
    a, deltas = regions.basin_cases(3, d1, d2)
    assert a.tolist() == [-8.0, 0.0, 8.0] and np.allclose(deltas[5], 8.0 * d1 + 0.0 * d2)  # row 1, column 2


def test_the_chunks_cover_every_cell_once_and_depend_on_the_grid_only():
    for n, size in ((81, 16), (5, 16), (48, 16), (1, 4)):
        parts = cells.chunks(n, size)
        assert sorted(np.concatenate(parts).tolist()) == list(range(n)) and max(map(len, parts)) <= size
    assert [p.tolist() for p in cells.chunks(10, 4)] == [[0, 3, 6, 9], [1, 4, 7], [2, 5, 8]]


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    """A results root with Task 2 on ``T_TINY`` s, its configuration, and its 2 x 2 basin on forked children."""
    root = tmp_path_factory.mktemp("basin")
    cfg = short_config(T=T_TINY)
    pipeline.ensure_nominal(cfg, root, log=lambda line: None)
    return cfg, root, regions.basin(cfg, root, 2, pool=executor.ForkPool(2), log=lambda line: None)


@pytest.fixture(scope="module")
def local_cluster():
    pool = executor.open_pool("dask", 2)
    yield pool
    pool.close()


def test_a_dask_pool_keeps_the_pools_contract_and_gives_the_forks_map(tiny, local_cluster):
    heard = []
    assert local_cluster.workers == 2
    assert local_cluster.map(divmod, [(7, 2), (9, 4), (1, 1)], lambda k, v: heard.append(k)) == \
        [(3, 1), (2, 1), (1, 0)]
    assert sorted(heard) == [0, 1, 2]
    assert local_cluster.submit(divmod, 9, 2).result() == (4, 1)
    with pytest.raises(TimeoutError):
        local_cluster.submit(time.sleep, 2.0).result(timeout=0.05)
    with pytest.raises(InputError, match="a bad item"):
        local_cluster.map(_raise, [("a bad item",)])
    cfg, root, forked = tiny
    assert same_maps(forked, regions.basin(cfg, root, 2, pool=local_cluster, log=lambda line: None))
    assert same_maps(forked, regions.basin(cfg, root, 2, pool=executor.SerialPool(), log=lambda line: None))


def test_the_trials_on_a_cluster_are_those_forked_here(tiny, local_cluster):
    from flexlink.app import trials as trials_mod
    from flexlink.loop.nominal import linearize

    cfg, root, _ = tiny
    c = config.build([("tracking.trials", 6, "test"), ("tracking.noise", (1e-3,), "test")], base=cfg)
    nominal = pipeline.ensure_nominal(c, root, log=lambda line: None)
    lin = linearize(nominal)
    quiet = lambda line: None  # noqa: E731
    _, forked = trials_mod.task_studies(c, "task4", nominal, lin, quiet, jobs=2)
    _, remote = trials_mod.task_studies(c, "task4", nominal, lin, quiet, jobs=2, pool=local_cluster)
    assert [s.name for s in remote] == [s.name for s in forked] == ["TV-LQR, MPC weights", "LTV MPC (cost-to-go)",
                                                                  "TV-LQR, clipped"]
    for a, b in zip(forked, remote):  # the noise is seeded by the trial's number, whoever runs it
        assert np.array_equal(a.error_norms, b.error_norms) and a.success_rate == b.success_rate
        assert a.noise_success_rate == b.noise_success_rate and a.qp_steps == b.qp_steps


def _raise(text):
    raise InputError(text)


def _save(path, study):
    record, source = study.provenance
    return results_io.save(path, "study", record, dict(study.arrays, status="ok", wall_time_s=study.time_s,
                                                           table=study.table()), source_fingerprint=source)


def test_the_basin_file_is_reused_only_when_it_fits(tiny, tmp_path, monkeypatch):
    cfg, root, study = tiny
    path = _save(tmp_path / "basin.npz", study)
    computed = []
    real = cells.run_many
    monkeypatch.setattr(cells, "run_many", lambda *a, **k: computed.append(1) or real(*a, **k))
    lines = []
    again = regions.basin(cfg, root, 2, pool=executor.SerialPool(), saved=path, log=lines.append)
    assert computed == [] and same_maps(study, again) and again.table() == study.table()
    assert lines == [f"reused {pipeline.relative(path)}"]
    with np.load(path) as data:  # a status that disagrees with its error is refused
        tampered = dict(data)
    tampered["ltv_status"] = np.where(tampered["ltv_status"] == "settled", "lost", "settled")
    np.savez(path, **tampered)
    regions.basin(cfg, root, 2, pool=executor.SerialPool(), saved=path, log=lines.append)
    assert computed == [1] and lines[-1] == f"recomputing the basin: {path}: ltv_status disagrees with " \
                                            "ltv_last_window_error"
    _save(path, study)  # another grid or plane is another map: recomputed, and named apart
    regions.basin(cfg, root, 2, ("th1", "th2"), pool=executor.SerialPool(), saved=path, log=lines.append)
    assert computed == [1, 1] and "was made with basin.plane" in lines[-1]
    assert regions.basin_name(2, ("th1", "th2")) == "basin_N-2_plane-th1-th2"
    assert regions.basin_name(41, ("delta", "th2")) == "basin"


def test_the_basin_figure_has_a_panel_per_controller_titled_with_its_share(tiny):
    from flexlink.present import study_plots, style

    style.setup(False, True)
    study = tiny[2]
    fig = study_plots.basin_study(study)
    titles = [ax.get_title() for ax in fig.axes]
    shares = [100 * np.mean(study.arrays[f"{k}_status"] == "settled") for k in regions.BASIN_CONTROLLERS]
    assert titles == [f"{label}: {s:.1f} % settles" for label, s in zip(study.arrays["labels"], shares)]


def test_the_basin_caption_counts_what_the_map_shows():
    from flexlink.present import study_captions

    labels = np.array(["TV-LQR", "LTV MPC", "NMPC RTI"])
    grid = {"tvlqr": [["settled", "lost"], ["lost", "lost"]], "ltv": [["settled", "settled"], ["lost", "lost"]],
            "rti": [["settled", "lost"], ["settled", "lost"]]}
    arrays = {"a": np.array([-8.0, 8.0]), "plane": np.array(["delta", "th2"]), "labels": labels,
              **{f"{k}_status": np.array(v) for k, v in grid.items()}}
    study = regions.Study("basin_N-2", "t", (), [], arrays, True, 0.0)
    ((name, what, look),) = study_captions.captions(study, config.DEFAULT)
    assert name == "basin_N-2" and "2 × 2 closed loops" in what
    assert look == ("the share of the plane from which each settles: TV-LQR 25.0 %, LTV MPC 50.0 %, NMPC RTI 50.0 %; "
                    "the NMPC settles from 1 of the 4 cells from which neither linear tracker does, and fails in 1 "
                    "from which one of them settles")


# --------------------------------------------------------------------------
# The longer ones.
# --------------------------------------------------------------------------


def _external_cluster(tmp_path, workers=2):
    """A scheduler and ``workers`` workers started as separate processes on loopback: (address, processes)."""
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    file = tmp_path / "scheduler.json"
    scheduler = subprocess.Popen([sys.executable, "-m", "distributed.cli.dask_scheduler", "--host", "127.0.0.1",
                                  "--port", "0", "--no-dashboard", "--scheduler-file", str(file)], cwd=ROOT, env=env,
                                 stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
    procs = [scheduler]
    t0 = time.monotonic()
    while not file.exists() and time.monotonic() - t0 < 30:
        time.sleep(0.1)
    for _ in range(workers):
        procs.append(subprocess.Popen([sys.executable, "-m", "distributed.cli.dask_worker", "--scheduler-file",
                                       str(file), "--nthreads", "1", "--no-dashboard", "--host", "127.0.0.1"],
                                      cwd=ROOT, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                                      start_new_session=True))
    import json

    return json.loads(file.read_text())["address"], procs


@pytest.mark.slow
def test_a_9_by_9_map_is_the_same_on_forks_a_local_cluster_and_a_scheduler_with_two_workers(tmp_path,
                                                                                           local_cluster):
    cfg = short_config()
    pipeline.ensure_nominal(cfg, tmp_path, log=lambda line: None)
    forked = regions.basin(cfg, tmp_path, 9, pool=executor.ForkPool(2), log=lambda line: None)
    assert same_maps(forked, regions.basin(cfg, tmp_path, 9, pool=local_cluster, log=lambda line: None))
    address, procs = _external_cluster(tmp_path)
    try:
        with executor.open_pool("dask", scheduler=address) as pool:
            pool.client.wait_for_workers(2, timeout=60)
            assert same_maps(forked, regions.basin(cfg, tmp_path, 9, pool=pool, log=lambda line: None))
    finally:
        for p in procs:
            os.killpg(p.pid, signal.SIGKILL)
            p.wait(timeout=30)


@pytest.mark.slow
def test_a_worker_killed_during_a_map_changes_nothing(tmp_path, capsys):
    cfg = short_config()
    pipeline.ensure_nominal(cfg, tmp_path, log=lambda line: None)
    undisturbed = regions.basin(cfg, tmp_path, 5, pool=executor.ForkPool(2), log=lambda line: None)
    address, procs = _external_cluster(tmp_path)
    killed = []

    def kill_one(k):  # as the first chunk comes back, SIGKILL a worker (its running chunk is lost)
        if not killed:
            killed.append(procs[1].pid)
            os.killpg(procs[1].pid, signal.SIGKILL)

    try:
        with executor.open_pool("dask", scheduler=address) as pool:
            pool.client.wait_for_workers(2, timeout=60)
            t0 = time.monotonic()
            again = regions.basin(cfg, tmp_path, 5, pool=pool, log=lambda line: None, on_cells=kill_one)
            seconds = time.monotonic() - t0
            left = pool.workers
    finally:
        for p in procs:
            os.killpg(p.pid, signal.SIGKILL)
            p.wait(timeout=30)
    assert killed and procs[1].returncode == -signal.SIGKILL and left == 1
    assert same_maps(undisturbed, again)
    print(f"killed worker {killed[0]} after the first chunk; the map of {3 * 25} loops completed on the other "
          f"worker in {seconds:.1f} s, equal to the undisturbed one")


def _script_status(tmp_path, args, delta):
    """The status of ``main_task4.py`` run from ``x_opt_0 + delta``, as its result file and exit say."""
    folder = tmp_path / "-".join(f"{v:.3f}" for v in delta)
    out = subprocess.run([sys.executable, "main_task4.py", *args, "--perturbation=" + ",".join(repr(float(v))
                         for v in delta), "--no-plots", "--results", str(folder)], cwd=ROOT, capture_output=True,
                         text=True, timeout=300)
    (path,) = folder.rglob("task4.npz")
    with np.load(path) as data:
        status = str(data["status"])
    assert out.returncode == (1 if status in ("lost", "diverged") else 0), out.stderr
    return status


@pytest.mark.slow
def test_a_cells_status_is_that_of_main_task4_from_its_perturbation(tmp_path):
    cfg = config.DEFAULT
    study = regions.basin(cfg, tmp_path, 5, pool=executor.ForkPool(2), log=lambda line: None)
    status = study.arrays["rti_status"]
    settled = status == "settled"
    edge = settled & ~(np.roll(settled, 1, 0) & np.roll(settled, -1, 0) & np.roll(settled, 1, 1)
                       & np.roll(settled, -1, 1))  # settled, beside a cell that is not
    a, deltas = regions.basin_cases(5, *regions.plane())
    picked = {"edge": np.argwhere(edge)[0], "lost": np.argwhere(status == "lost")[0],
              "settled": np.argwhere(settled & ~edge & (np.abs(a)[None, :] + np.abs(a)[:, None] > 0))}
    picked["settled"] = picked["settled"][0] if len(picked["settled"]) else np.argwhere(settled)[0]
    for what, (i, j) in picked.items():
        want = status[i, j]
        assert what != "lost" or want == "lost"
        assert _script_status(tmp_path, ["--mpc", "nonlinear"], deltas[i * 5 + j]) == want, (what, i, j)


