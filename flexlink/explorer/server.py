"""The explorer's HTTP server: the page, its fields, and the results of a configuration.

Routes (nothing else exists; no path from a request ever reaches the file system):

- ``GET /`` and ``GET /static/<name>``: the page, from the files of ``STATIC`` read at start-up;
- ``GET /api/fields``: the inputs, their groups, choices and defaults, the trackers, the colours;
- ``POST /api/solve`` ``{"settings": {key: text}, "stage": "task2"|"tracking", "client": id, "seq": n}``:
  Task 2's result, or the tracker's, as a ``frame``: a JSON head and the float32 time series (no base64
  and no parsing of numbers for the page); 400 with ``{"error": {"field", "message"}}`` for a bad value
  (the command line's message, nothing solved), 409 when a newer request of the same client superseded it;
- ``POST /api/toml`` ``{"settings": ...}``: the configuration as a TOML file for ``--config``.

Every request is bounded: a body of at most ``MAX_BODY`` bytes, of type JSON, each value through the
configuration's validation (``fields.configure``); a socket that stays silent ``SOCKET_TIMEOUT`` seconds is
closed. A request that fails in any way gets an answer (4xx for the client's mistakes, 500 with a line on
the server's output for a bug) and the server goes on. Bound to a loopback address, it also refuses a
``Host`` header that names another machine (a page of another site that resolves its name to 127.0.0.1).
"""

import concurrent.futures
import http.server
import importlib.resources
import ipaddress
import json
import socket
import sys
import threading
import traceback
import urllib.parse
import webbrowser

from flexlink import cli
from flexlink.app import config
from flexlink.base.errors import InputError
from flexlink.explorer import compute, fields
from flexlink.explorer.worker import Busy, Superseded, Worker
from flexlink.present import style

HOST, PORT = "127.0.0.1", 8050
MAX_BODY = 16 * 1024  # bytes of a request body
SOCKET_TIMEOUT = 30.0  # seconds a connection may stay silent
JOB_TIMEOUT = 300.0  # seconds a request waits for its result
MAX_CLIENT_ID = 64
STATIC = {  # route -> (file of flexlink/explorer/static, content type)
    "/": ("index.html", "text/html; charset=utf-8"),
    "/static/explorer.css": ("explorer.css", "text/css; charset=utf-8"),
    "/static/chart.js": ("chart.js", "text/javascript; charset=utf-8"),
    "/static/arm.js": ("arm.js", "text/javascript; charset=utf-8"),
    "/static/explorer.js": ("explorer.js", "text/javascript; charset=utf-8"),
}
HEADERS = {
    "Content-Security-Policy": "default-src 'self'; img-src 'self' data: blob:; style-src 'self'; "
                               "script-src 'self'; connect-src 'self'; frame-ancestors 'none'",
    "X-Content-Type-Options": "nosniff",
    "Referrer-Policy": "no-referrer",
    "Cache-Control": "no-store",
}


def frame(head, blob):
    """``uint32 n`` (little-endian), ``n`` bytes of the JSON ``head`` (padded with spaces so that the
    floats start at a multiple of 4), then ``blob``."""
    text = json.dumps(head, allow_nan=False, separators=(",", ":")).encode()
    text += b" " * (-(4 + len(text)) % 4)
    return len(text).to_bytes(4, "little") + text + blob


class ClientError(Exception):
    """A request the server refuses: an HTTP status and one line."""

    def __init__(self, status, message):
        super().__init__(message)
        self.status = status


def is_loopback(host):
    """Whether ``host`` (a name or an address) is this machine only."""
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host.strip("[]")).is_loopback
    except ValueError:
        return False


class App:
    """What every request shares: the page's files, the fields, the engine and its one worker."""

    def __init__(self, available=None):
        folder = importlib.resources.files("flexlink.explorer") / "static"
        self.static = {route: ((folder / name).read_bytes(), kind) for route, (name, kind) in STATIC.items()}
        self.engine = compute.Engine()
        self.worker = Worker()
        self.available = available  # bytes the memory check assumes (None: what the system says)
        self._check = threading.Lock()
        default = config.DEFAULT
        tracker = next(t for t in fields.TRACKERS if t.name == fields.DEFAULT_TRACKER)
        defaults = fields.values(default, tracker)
        self.fields = dict(
            fields=[dict(f, default=defaults[f["key"]]) for f in fields.describe()],
            groups=[name for name, _ in fields.GROUPS],
            trackers=[dict(name=t.name, label=t.label, task=t.task) for t in fields.TRACKERS],
            default_tracker=fields.DEFAULT_TRACKER, colors=style.PALETTE,
            styles={k: v["color"] for k, v in style.STYLE.items()}, max_text=fields.MAX_TEXT,
            labels=dict(states=style.STATE_LABELS, torque=style.TORQUE_LABEL, error_norm=style.ENORM_LABEL),
        )

    def configure(self, settings):
        """``(Config, Tracker)`` of the page's fields (``fields.configure``), one check at a time."""
        with self._check:
            return fields.configure(settings, self.available)

    def solve(self, request):
        """The answer to ``POST /api/solve``: ``(status, JSON-ready head, blob of the time series)``."""
        stage, client, seq = _stage(request), _client(request), _seq(request)
        cfg, tracker = self.configure(request.get("settings", {}))
        if stage == "task2":
            job = lambda: self.engine.trajectory(cfg)  # noqa: E731
        else:
            job = lambda: self.engine.tracking(cfg, tracker)  # noqa: E731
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

    def warm(self):
        """Compute the default configuration's results before the first page asks for them."""
        cfg, tracker = self.configure({})
        self.worker.submit(None, 0, lambda: self.engine.tracking(cfg, tracker))

    def close(self):
        self.worker.close()


def _stage(request):
    stage = request.get("stage")
    if stage not in ("task2", "tracking"):
        raise ClientError(400, f"stage must be task2 or tracking, got {str(stage)[:40]!r}")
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


class Handler(http.server.BaseHTTPRequestHandler):
    """One connection; ``server.app`` holds the shared state."""

    server_version = "flexlink-explorer"
    sys_version = ""
    protocol_version = "HTTP/1.1"
    timeout = SOCKET_TIMEOUT
    wbufsize = 1 << 16  # headers and body leave in one write (handle_one_request flushes)

    def setup(self):
        super().setup()
        self.connection.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)  # no 40 ms Nagle wait

    def do_GET(self):
        self._guard(self._get)

    def do_POST(self):
        self._guard(self._post)

    def log_message(self, format, *args):  # quiet: the page is the log
        pass

    def _guard(self, handle):
        try:
            self._check_host()
            handle()
        except ClientError as err:
            self._json(err.status, dict(error=dict(field=None, message=str(err))))
        except InputError as err:
            self._json(400, dict(error=dict(field=err.field, message=cli.message(err))))
        except (BrokenPipeError, ConnectionResetError, socket.timeout):
            self.close_connection = True
        except Exception as err:  # noqa: BLE001 (a bug: said on the server's output, and the server goes on)
            traceback.print_exc(file=sys.stderr)
            self._json(500, dict(error=dict(field=None, message=f"internal error: {type(err).__name__}")))

    def _check_host(self):
        allowed = self.server.allowed_hosts
        host = (self.headers.get("Host") or "").lower()
        if allowed is not None and host not in allowed:
            self.close_connection = True
            raise ClientError(403, "the Host header does not name this server")

    def _get(self):
        path = urllib.parse.urlsplit(self.path).path
        if path == "/api/fields":
            return self._json(200, self.server.app.fields)
        if path not in self.server.app.static:
            raise ClientError(404, "not found")
        body, kind = self.server.app.static[path]
        self._send(200, body, kind)

    def _post(self):
        path = urllib.parse.urlsplit(self.path).path
        if path not in ("/api/solve", "/api/toml"):
            self._drain()
            raise ClientError(404, "not found")
        request = self._body()
        app = self.server.app
        if path == "/api/solve":
            status, head, blob = app.solve(request)
            if blob is None:
                return self._json(status, head)
            return self._send(status, frame(head, blob), "application/octet-stream")
        cfg, tracker = app.configure(request.get("settings", {}))
        text = fields.toml(cfg, request.get("settings", {}))
        name = f"flexlink-{tracker.task}-{cfg.fingerprint(tracker.task)[:8]}.toml"
        self._send(200, text.encode(), "application/toml; charset=utf-8",
                   {"Content-Disposition": f'attachment; filename="{name}"'})

    def _length(self):
        text = self.headers.get("Content-Length")
        if text is None:
            self.close_connection = True
            raise ClientError(411, "a body needs a Content-Length")
        try:
            length = int(text)
        except ValueError:
            length = -1
        if not 0 <= length <= MAX_BODY:
            self.close_connection = True
            raise ClientError(413, f"a body may hold at most {MAX_BODY} bytes, got {text[:20]!r}")
        return length

    def _drain(self):
        try:
            length = self._length()
        except ClientError:
            return
        self.rfile.read(length)

    def _body(self):
        """The request's JSON object (bounded in size)."""
        length = self._length()
        data = self.rfile.read(length)
        kind = (self.headers.get("Content-Type") or "").split(";")[0].strip().lower()
        if kind != "application/json":
            raise ClientError(415, "the body must be application/json")
        try:
            request = json.loads(data)
        except (UnicodeDecodeError, json.JSONDecodeError, RecursionError):
            raise ClientError(400, "the body is not valid JSON") from None
        if not isinstance(request, dict):
            raise ClientError(400, "the body must be a JSON object")
        return request

    def _json(self, status, body):
        self._send(status, json.dumps(body, allow_nan=False, separators=(",", ":")).encode(),
                   "application/json")

    def _send(self, status, body, kind, extra=None):
        self.send_response(status)
        for name, value in {**HEADERS, "Content-Type": kind, "Content-Length": str(len(body)), **(extra or {})}.items():
            self.send_header(name, value)
        if self.close_connection:
            self.send_header("Connection", "close")
        self.end_headers()
        self.wfile.write(body)


class Server(http.server.ThreadingHTTPServer):
    """A thread per connection; ``app`` and the ``Host`` names it answers (``None``: any)."""

    daemon_threads = True
    request_queue_size = 64

    def __init__(self, host, port, app, allow_remote=False):
        self.address_family = socket.AF_INET6 if ":" in host else socket.AF_INET
        super().__init__((host, port), Handler)
        self.app = app
        self.url = f"http://{f'[{host}]' if ':' in host else host}:{self.server_port}/"
        names = {host, "localhost", "127.0.0.1", "[::1]"} if is_loopback(host) and not allow_remote else None
        self.allowed_hosts = None if names is None else {f"{n}:{self.server_port}" for n in names}

    def handle_error(self, request, client_address):  # a connection's failure ends that connection only
        print(f"explorer: a request from {client_address[0]} failed: {sys.exc_info()[1]!r}", file=sys.stderr)


def start(host=HOST, port=PORT, allow_remote=False, available=None):
    """A ``Server`` listening on ``host:port`` (port 0: any free one), not yet serving. Raises ``InputError``
    for a host that is not a loopback address without ``allow_remote``, or one it cannot listen on."""
    if not is_loopback(host) and not allow_remote:
        raise InputError(f"--host: {host} is not a loopback address; the explorer serves this machine only "
                         f"unless --allow-remote is given")
    if not 0 <= port <= 65535:
        raise InputError(f"--port must be between 0 and 65535, got {port}")
    app = App(available)
    try:
        return Server(host, port, app, allow_remote)
    except OSError as err:
        app.close()
        raise InputError(f"--port: cannot listen on {host}:{port} ({err.strerror or err})") from None


def _open(url, log):
    if not webbrowser.open(url):
        log(f"explorer: no browser could be opened here; open {url} in one")


def serve(host=HOST, port=PORT, allow_remote=False, open_browser=True, log=print):
    """Serve the explorer until Ctrl-C (or SIGTERM); returns 0."""
    server = start(host, port, allow_remote)
    if allow_remote:
        print(f"warning: --allow-remote: every machine that reaches {server.url} can use the explorer "
              f"(no authentication)", file=sys.stderr)
    server.app.warm()
    log(f"explorer: {server.url} (Ctrl-C stops it)")
    if open_browser:
        threading.Thread(target=_open, args=(server.url, log), daemon=True).start()
    try:
        server.serve_forever(poll_interval=0.25)
    except KeyboardInterrupt:
        log("explorer: stopped")
    finally:
        server.server_close()
        server.app.close()
    return 0
