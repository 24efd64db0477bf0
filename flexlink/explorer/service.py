"""What the explorer's requests share, apart from HTTP: the page's files, its fields, the engine and its worker.

``App.solve`` answers ``POST /api/solve``, ``App.plan`` ``POST /api/plan``, ``App.toml`` ``POST /api/toml``
(see ``server``). Each checks its request's fields and raises ``ClientError`` (an HTTP status and one
line), ``InputError`` (a bad setting, in the command line's words) or returns its answer. A numerical
failure of a solve is ``ClientError`` 422 with the failure's status.
"""

import concurrent.futures
import importlib.resources
import threading

from dynamics import PARAM_NAMES, PARAMETER_SETS
from flexlink.app import config
from flexlink.explorer import compute, docs, fields
from flexlink.explorer.worker import Busy, Superseded, Worker
from flexlink.present import style

JOB_TIMEOUT = 300.0  # seconds a request waits for its result
MAX_CLIENT_ID = 64
_JS, _CSS = "text/javascript; charset=utf-8", "text/css; charset=utf-8"
STATIC = {  # route -> (file of flexlink/explorer/static, content type)
    "/": ("index.html", "text/html; charset=utf-8"),
    "/static/uPlot.min.css": ("uPlot.min.css", _CSS),
    "/static/explorer.css": ("explorer.css", _CSS),
    "/static/uPlot.iife.min.js": ("uPlot.iife.min.js", _JS),
    "/static/plots.js": ("plots.js", _JS),
    "/static/views.js": ("views.js", _JS),
    "/static/form.js": ("form.js", _JS),
    "/static/arm.js": ("arm.js", _JS),
    "/static/explorer.js": ("explorer.js", _JS),
}
NEEDS = {"trials": ("tracking.trials", "set tracking.trials to a number of trials"),
         "pulse": ("tracking.pulse", "set tracking.pulse to true")}  # a stage that its field switches on


class ClientError(Exception):
    """A request the server refuses: an HTTP status and one line (a ``NumericalError`` of a solve reaches the
    server as it is: its 422 and status)."""

    def __init__(self, status, message):
        super().__init__(message)
        self.status = status


def _stage(request):
    stage = request.get("stage")
    if not isinstance(stage, str) or stage not in compute.STAGES:
        raise ClientError(400, f"stage must be one of {', '.join(compute.STAGES)}, got {str(stage)[:40]!r}")
    return stage


def _client(request):
    client = request.get("client")
    if client is not None and not (isinstance(client, str) and 0 < len(client) <= MAX_CLIENT_ID):
        raise ClientError(400, f"client must be a text of 1 to {MAX_CLIENT_ID} characters")
    return client


def _seq(request):
    seq = request.get("seq", 0)
    if isinstance(seq, bool) or not isinstance(seq, int) or not 0 <= seq < 2 ** 53:
        raise ClientError(400, f"seq must be a non-negative integer, got {str(seq)[:40]!r}")
    return seq


def _meta():
    """What ``GET /api/fields`` gives the page: the fields with their defaults, the trackers, the styles."""
    tracker = next(t for t in fields.TRACKERS if t.name == fields.DEFAULT_TRACKER)
    defaults = fields.values(config.DEFAULT, tracker)
    return dict(
        fields=[dict(f, default=defaults[f["key"]]) for f in fields.describe()],
        groups=[name for name, _ in fields.GROUPS], stages=list(compute.STAGES),
        trackers=[dict(name=t.name, label=t.label, task=t.task, style=t.style) for t in fields.TRACKERS],
        default_tracker=fields.DEFAULT_TRACKER, colors=style.PALETTE,
        styles={k: v["color"] for k, v in style.STYLE.items()}, max_text=fields.MAX_TEXT,
        labels=dict(states=style.STATE_LABELS, torque=style.TORQUE_LABEL, error_norm=style.ENORM_LABEL),
        doc=docs.ROUTE,
    )


class App:
    """What every request shares: the page's files, the fields, the engine and its one worker."""

    def __init__(self, available=None):
        folder = importlib.resources.files("flexlink.explorer") / "static"
        self.static = {route: ((folder / name).read_bytes(), kind) for route, (name, kind) in STATIC.items()}
        self.static[docs.ROUTE] = (docs.page(), "text/html; charset=utf-8")
        self.engine = compute.Engine()
        self.worker = Worker()
        self.available = available  # bytes the memory check assumes (None: what the system says)
        self._check = threading.Lock()
        self.fields = _meta()

    def configure(self, settings):
        """``(Config, Tracker)`` of the page's fields (``fields.configure``), one check at a time."""
        with self._check:
            return fields.configure(settings, self.available)

    def solve(self, request):
        """The answer to ``POST /api/solve``: ``(status, JSON-ready head, blob of the time series)``."""
        stage, client, seq = _stage(request), _client(request), _seq(request)
        cfg, tracker = self.configure(request.get("settings", {}))
        if stage in NEEDS:
            key, what = NEEDS[stage]
            if not fields.value_of(cfg, key):
                raise ClientError(400, f"the {stage} view has nothing to compute: {what}")
        job = lambda: self.engine.solve(stage, cfg, tracker)  # noqa: E731
        try:
            result, cached = self.worker.submit(client, seq, job).result(JOB_TIMEOUT)
        except Superseded:
            return 409, dict(seq=seq, stage=stage, superseded=True), None
        except Busy:
            raise ClientError(503, "the explorer is busy: too many requests are waiting") from None
        except concurrent.futures.TimeoutError:
            raise ClientError(503, f"no result within {JOB_TIMEOUT:g} s; it is still being computed") from None
        body = dict(seq=seq, stage=stage, cached=cached, result=result, tracker=tracker.name,
                    values=fields.values(cfg, tracker))
        return 200, body, result.blob

    def plan(self, request):
        """The answer to ``POST /api/plan``: what solving ``stages`` for ``settings`` will do, in words."""
        cfg, tracker = self.configure(request.get("settings", {}))
        stages = request.get("stages", ["task2", "tracking"])
        if not isinstance(stages, list) or not all(isinstance(s, str) and s in compute.STAGES for s in stages):
            raise ClientError(400, f"stages must be a list of {', '.join(compute.STAGES)}")
        todo = [s for s in stages if not self.engine.cached(s, cfg, tracker)]
        new = bool(todo) and not self.engine.knows(cfg)
        steps = [f"building the model's kernels for {_model_words(cfg)}, about {_seconds(self.engine.build_s)}"
                 ] if new else []
        steps += [_stage_words(s, cfg, tracker) for s in todo]
        return dict(steps=steps, new_model=new, cached=[s for s in stages if s not in todo],
                    estimate_s=self.engine.build_s if new else None)

    def toml(self, request):
        """``(file name, TOML text)`` of ``POST /api/toml``."""
        cfg, tracker = self.configure(request.get("settings", {}))
        text = fields.toml(cfg, request.get("settings", {}))
        return f"flexlink-{tracker.task}-{cfg.fingerprint(tracker.task)[:8]}.toml", text

    def warm(self):
        """Compute the default configuration's results before the first page asks for them."""
        cfg, tracker = self.configure({})
        self.worker.submit(None, 0, lambda: self.engine.solve("tracking", cfg, tracker, warm=True))

    def close(self):
        self.worker.close()


def _model_words(cfg):
    """The model of ``cfg`` in words: what differs from its parameter set's defaults."""
    base = PARAMETER_SETS[cfg.param_set].as_array()
    changed = [f"{name} = {value:g}" for name, value, default in zip(PARAM_NAMES, cfg.params.as_array(), base)
               if value != default]
    if cfg.dt != config.DEFAULT.dt:
        changed.append(f"dt = {cfg.dt:g} s")
    if cfg.method != config.DEFAULT.method:
        changed.append(cfg.method)
    return ", ".join(changed) or f"Set {cfg.param_set}"


def _stage_words(stage, cfg, tracker):
    N = round(cfg.task2.T / cfg.dt)
    if stage == "task2":
        return f"Newton's method on {N} samples"
    if stage == "task1":
        return "Task 1's two cases"
    if stage == "tracking":
        return f"the {tracker.label} over {N - 1} steps"
    if stage == "trials":
        return f"{cfg.tracking.trials} trials of {tracker.label}"
    return "the pulse scenario"


def _seconds(s):
    return f"{s:.1f} s" if s < 10 else f"{s:.0f} s"
