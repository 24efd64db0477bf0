"""The explorer's results for a configuration, cached by fingerprint, in bounded memory.

Each stage of the page is computed by the scripts' own functions (``results``): ``task2`` (Newton's
optimum), ``tracking`` (the chosen tracker's closed loop), ``task1`` (Task 1's two cases), ``trials`` (the
robustness trials) and ``pulse`` (the pulse scenario). A result is cached under its stage and the
fingerprint of the configuration's slice that it depends on (``Config.fingerprint``), so a change
re-solves only what it changes: a weight of Task 2 re-solves Task 2 and the tracker, a setting of the MPC
only the MPC; the number of trials re-runs only the trials.

Memory stays bounded however many distinct values arrive:

- at most ``MAX_RESULTS`` results and ``MAX_BYTES`` bytes of them, the least recently used dropped first;
- at most ``MAX_BASELINES`` of Task 4's TV-LQR baselines (``runs.Baselines``, about 2 MB each at 6,100 steps,
  outside ``MAX_BYTES``), which a change of the MPC's horizon, terminal weight, solver or kind reuses;
- at most ``MAX_MODELS`` models ``(params, dt, method)``. The library keeps every model's compiled kernels
  in module-level ``functools.lru_cache``\\ s (``dynamics.model``, Newton's and the NMPC's kernels, the sweeps'
  chunks), which are bounded by their own sizes, or not at all. When a model beyond ``MAX_MODELS`` arrives,
  the engine drops the results of the least recently used one and empties those caches (``release``), so
  that only the models it keeps are built again, from the compile cache on disk (about 20 to 50 ms each).

A numerical failure inside a solve (``NumericalError``, or a numerical exception of numpy or Python) is
cached as a ``Failure`` and raised as a ``NumericalError``: the server answers it with 422 and its line.
"""

import collections
import ctypes
import ctypes.util
import gc
import sys
import threading
import time
from typing import NamedTuple

import numpy as np

from flexlink.app import config, optimal_trajectory, pipeline, runs
from flexlink.base.errors import NumericalError
from flexlink.explorer import results

MAX_RESULTS = 64  # results kept
MAX_BYTES = 256 * 2**20  # and their bytes (a Task 2 entry at 6,100 steps holds about 1.5 MB)
MAX_MODELS = 8  # models whose compiled kernels are kept
MAX_BASELINES = 4  # Task 4's baselines kept (runs.Baselines: about 2 MB each at 6,100 steps)
MAX_COMPUTED = 10_000  # keys of the latest computations kept in Engine.computed (a list of small tuples)
BUILD_S = 3.0  # seconds a new model's kernels take to compile, until one is measured
STAGES = ("task2", "tracking", "task1", "trials", "pulse")
NUMERICAL = (ArithmeticError, np.linalg.LinAlgError, RuntimeWarning)  # raised by numpy or Python in a solve
ROOTS = ("flexlink", "dynamics", "equilibrium", "cost", "reference_curve", "ltv_solver_LQR", "solver_MPC")


class Failure(NamedTuple):
    """A solve that failed numerically: its status and its one line."""

    status: str
    message: str
    nbytes: int = 256


def _libc_trim():
    """``malloc_trim(0)`` of glibc, or a no-op elsewhere: the freed kernels' heap goes back to the system."""
    name = ctypes.util.find_library("c")
    try:
        return ctypes.CDLL(name).malloc_trim if name and sys.platform.startswith("linux") else (lambda pad: 0)
    except (OSError, AttributeError):
        return lambda pad: 0


_trim = _libc_trim()


def release():
    """Empty the library's module-level caches (those of the project's modules that are loaded) and give the
    freed memory back: the compiled models they held are built again when used. Returns how many."""
    count = 0
    for name, module in list(sys.modules.items()):
        if module is None or name.split(".")[0] not in ROOTS:
            continue
        for value in list(vars(module).values()):
            if callable(getattr(value, "cache_clear", None)) and hasattr(value, "cache_info"):  # an lru_cache
                value.cache_clear()
                count += 1
    gc.collect()
    _trim(0)
    return count


def main_config(cfg):
    """``cfg`` without trials and pulse: what the tracker's own closed loop depends on."""
    if not (cfg.tracking.trials or cfg.tracking.pulse):
        return cfg
    return config.build([("tracking.trials", 0, "explorer"), ("tracking.pulse", False, "explorer")], base=cfg)


def model_key(cfg):
    """The model every result of ``cfg`` is computed on."""
    return cfg.params, cfg.dt, cfg.method


def stage_key(stage, cfg, tracker):
    """The cache key of ``stage`` for ``cfg`` and ``tracker``: the fingerprints of what it depends on."""
    if stage == "task2":
        return ("task2", cfg.fingerprint("task2"))
    if stage == "task1":
        return ("task1", cfg.fingerprint("task1"), cfg.fingerprint("task1_compare"))
    if stage == "tracking":
        return (tracker.task, main_config(cfg).fingerprint(tracker.task), tracker.name)
    other = ("tracking.pulse", False, "explorer") if stage == "trials" else ("tracking.trials", 0, "explorer")
    return (stage, config.build([other], base=cfg).fingerprint(tracker.task), tracker.name)


def baseline_key(cfg):
    """What Task 4's baselines depend on (``runs.Baselines``): the nominal, the tracking settings and the plant
    (Task 3's slice), and the MPC's weights and bounds; not its horizon, terminal weight, solver or kind."""
    Q, R, _ = cfg.mpc.matrices()
    return cfg.fingerprint("task3"), Q.tobytes(), R.tobytes(), cfg.torque_bounds()


class Engine:
    """Results by fingerprint: ``solve(stage, cfg, tracker)``, each computed at most once while it stays
    among the kept ones. ``computed`` lists the keys of the latest computations, in order (what a change
    re-solved; its older half goes past ``MAX_COMPUTED``); ``released`` counts the models dropped."""

    def __init__(self, size=MAX_RESULTS, max_bytes=MAX_BYTES, models=MAX_MODELS):
        self.size, self.max_bytes, self.max_models = size, max_bytes, models
        self._cache = collections.OrderedDict()  # key -> (Result | Failure, model key)
        self._models = collections.OrderedDict()  # model key -> None, least recently used first
        self._lock = threading.Lock()
        self._warm = set()  # keys computed before any page asked for them
        self._baselines = collections.OrderedDict()  # baseline_key -> (runs.Baselines, model key), least recently
        # used first: at most MAX_BASELINES, dropped with their model
        self.computed = []
        self.released = 0
        self.build_s = BUILD_S

    @property
    def bytes(self):
        """The bytes the kept results hold."""
        with self._lock:
            return sum(value.nbytes for value, _ in self._cache.values())

    def __len__(self):
        return len(self._cache)

    def knows(self, cfg):
        """Whether ``cfg``'s model is among the kept ones (its kernels are in memory)."""
        with self._lock:
            return model_key(cfg) in self._models

    def cached(self, stage, cfg, tracker):
        """Whether ``stage``'s result for ``cfg`` is kept."""
        with self._lock:
            return stage_key(stage, cfg, tracker) in self._cache

    def _get(self, key):
        with self._lock:
            if key not in self._cache:
                return None
            self._cache.move_to_end(key)
            value, model = self._cache[key]
            if model in self._models:
                self._models.move_to_end(model)
            return value

    def _put(self, key, value, model):
        with self._lock:
            self._cache[key] = (value, model)
            self._cache.move_to_end(key)
            self.computed.append(key)
            if len(self.computed) > MAX_COMPUTED:
                del self.computed[: MAX_COMPUTED // 2]
            total = sum(v.nbytes for v, _ in self._cache.values())
            while len(self._cache) > 1 and (len(self._cache) > self.size or total > self.max_bytes):
                _, (old, _) = self._cache.popitem(last=False)
                total -= old.nbytes

    def _use_model(self, cfg):
        """Mark ``cfg``'s model as used; beyond ``max_models``, drop the oldest one and release the caches.
        Returns whether the model is new here (its kernels are built or loaded)."""
        key = model_key(cfg)
        with self._lock:
            new = key not in self._models
            self._models[key] = None
            self._models.move_to_end(key)
            dropped = []
            while len(self._models) > self.max_models:
                dropped.append(self._models.popitem(last=False)[0])
            for k in [k for k, (_, model) in self._cache.items() if model in dropped]:
                del self._cache[k]
            for k in [k for k, (_, model) in self._baselines.items() if model in dropped]:
                del self._baselines[k]  # they hold the model too (their Sensing's)
        if dropped:
            release()
            self.released += len(dropped)
        return new

    def solve(self, stage, cfg, tracker, warm=False):
        """``(result, cached)`` of ``stage`` for ``cfg``; raises ``NumericalError`` for a failed solve.
        ``warm``: computed before a page asks, so that the first answer does not say "cached"."""
        key = stage_key(stage, cfg, tracker)
        hit = self._get(key)
        if hit is None:
            new = self._use_model(cfg)
            t0 = time.perf_counter()
            try:
                hit = self._compute(stage, cfg, tracker, warm)
            except NumericalError as err:
                hit = Failure(err.status, err.detail)
            except NUMERICAL as err:
                hit = Failure("numerical_error", f"{type(err).__name__}: {err}")
            if isinstance(hit, results.Result):
                hit["wall_ms"] = 1e3 * (time.perf_counter() - t0)
                hit["new_model"] = new
                if new and stage == "task2":
                    self.build_s = max(0.0, hit["wall_ms"] / 1e3 - hit["solve_ms"] / 1e3)
            self._put(key, hit, model_key(cfg))
            if warm:
                self._warm.add(key)
            cached = False
        else:
            cached = not (key in self._warm and not warm)
            self._warm.discard(key)
        if isinstance(hit, Failure):
            raise NumericalError(hit.status, hit.message)
        return hit, cached

    def _baselines_of(self, cfg, solved):
        """Task 4's baselines for ``cfg``, kept for the last ``MAX_BASELINES`` keys: a change of the MPC's
        horizon, terminal weight, solver or kind runs only the MPC's loop."""
        key = baseline_key(cfg)
        with self._lock:
            if key in self._baselines:
                self._baselines.move_to_end(key)
                return self._baselines[key][0]
        kept = runs.baselines(cfg, solved.nominal, solved.lin)
        with self._lock:
            self._baselines[key] = (kept, model_key(cfg))
            while len(self._baselines) > MAX_BASELINES:
                self._baselines.popitem(last=False)
        return kept

    def _compute(self, stage, cfg, tracker, warm):
        if stage == "task2":
            return results.trajectory_result(optimal_trajectory.solve(cfg, "task2"), cfg)
        if stage == "task1":
            main, compare = (optimal_trajectory.solve(cfg, task) for task in ("task1", "task1_compare"))
            return results.task1_result(main, compare, cfg)
        solved, _ = self.solve("task2", cfg, tracker, warm)
        if solved.nominal is None:  # the command line stops here too (pipeline.ensure_nominal)
            message = f"{pipeline.LABELS['task2']} did not converge: {solved['message']}"
            return results.Result(task=tracker.task, tracker=tracker.name, label=tracker.label, style=tracker.style,
                                  status="not_run", message=f"{solved['status']}: {message}", reason=message)
        if stage == "tracking":
            main = main_config(cfg)
            if tracker.task == "task3":
                run = runs.run_task3(main, solved.nominal, solved.lin)
            else:
                run = runs.run_task4(main, solved.nominal, solved.lin, self._baselines_of(main, solved))
            return results.tracking_result(run, main, tracker, solved.lin)
        if stage == "trials":
            summaries, styles = results.trials_of(cfg, tracker.task, solved.nominal, solved.lin)
            return results.trials_result(summaries, cfg, tracker, styles)
        scenario = results.pulse_of(cfg, tracker.task, solved.nominal, solved.lin)
        return results.pulse_result(scenario, cfg, tracker, solved.nominal)
