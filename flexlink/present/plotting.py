"""The figures' entry points for the scripts, and the ``Drawer`` that draws them in worker processes while
the next task computes.

The figures themselves live by concern: ``trajectory_plots`` (Tasks 1 and 2), ``tracking_plots``
(Tasks 3 and 4), ``scenario_plots`` (the disturbance scenarios and the trials).
"""

from flexlink.base import executor
from flexlink.present.panels import active_intervals
from flexlink.present.scenario_plots import scenario_runs_figure, trial_error_norms
from flexlink.present.tracking_plots import tracking_task_figures
from flexlink.present.trajectory_plots import task1_vs_task2, trajectory_task_figures

__all__ = ["Drawer", "active_intervals", "scenario_runs_figure", "task1_vs_task2", "tracking_task_figures",
           "trajectory_task_figures", "trial_error_norms"]

class Drawer:
    """Draws figures through an executor (``base.executor``), so that the next task computes meanwhile.

    ``submit(fn, *args)`` runs ``fn(*args)``, which returns the paths it wrote, in a worker process, at
    most ``jobs`` at a time; ``wait()`` returns every path so far. With ``jobs = 0``, without ``os.fork``,
    or when windows were asked for, ``submit`` draws at once in this process.
    """

    def __init__(self, jobs=None, show=False):
        jobs = executor.cores() if jobs is None else jobs
        self.pool = executor.ForkPool(jobs) if executor.CAN_FORK and jobs > 0 and not show else None
        self._futures = []
        self.paths = []

    @classmethod
    def for_outputs(cls, out):
        """The drawer of a script's ``cli.Outputs``: ``--jobs N`` leaves one core to the computing."""
        return cls(None if out.jobs is None else out.jobs - 1, out.show)

    def submit(self, fn, *args):
        if self.pool is None:
            self.paths += fn(*args)
        else:
            self._futures.append(self.pool.submit(fn, *args))

    def wait(self):
        """Wait for every figure; returns all the paths written so far. A failed figure raises its error
        (``WorkerError`` for a bug, with its traceback above) after the others are done."""
        futures, self._futures = self._futures, []
        failed = None
        for future in futures:
            try:
                self.paths += future.result()
            except Exception as err:  # the first failure is raised once every worker is collected
                failed = failed or err
        if failed is not None:
            raise failed
        return self.paths
