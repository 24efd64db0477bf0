"""The explorer's HTTP server: the page, its fields, and the results of a configuration.

Routes (nothing else exists; no path from a request ever reaches the file system):

- ``GET /`` and ``GET /static/<name>``: the page, from the files of ``service.STATIC`` read at start-up
  (uPlot among them, vendored from npm: ``static/VENDOR.txt``);
- ``GET /docs/model``: docs/model.md as a page, each heading with its id (``docs``), which the fields' help
  links to;
- ``GET /api/fields``: the inputs, their groups, choices, defaults and help, the trackers, the colours;
- ``POST /api/solve`` ``{"settings": {key: text}, "stage": STAGE, "client": id, "seq": n}``, where STAGE is
  ``task2``, ``tracking``, ``task1``, ``trials`` or ``pulse`` (``compute.STAGES``): that result as a
  ``frame``, a JSON head and the float32 time series (no base64 and no parsing of numbers for the page);
  400 with ``{"error": {"field", "message"}}`` for a bad value (the command line's message, nothing
  solved), 422 with ``{"error": {"field": null, "message", "status"}}`` for a numerical failure of the solve,
  409 when a newer request of the same client superseded it;
- ``POST /api/plan`` ``{"settings", "stages"}``: what solving them will do (a new model's kernels, cached
  results), in words, before it is done;
- ``POST /api/toml`` ``{"settings": ...}``: the configuration as a TOML file for ``--config``.

Every request is bounded: a body of at most ``MAX_BODY`` bytes, of type JSON, each value through the
configuration's validation (``fields.configure``). At most ``MAX_CONNECTIONS`` connections are served at
once (a thread each; one more is answered 503 and closed), and a connection that has not sent its request,
headers and body, within ``REQUEST_S`` seconds is closed (the serving loop checks every ``poll_interval``).
A request that fails in any way gets an answer (4xx for the client's mistakes, 500 with a line on the
server's output for a bug) and the server goes on. Bound to a loopback address, it refuses a ``Host``
header that names another machine (a page of another site that resolves its name to 127.0.0.1); whatever
the address, a request whose ``Origin`` is not the page's own is refused with 403.
"""

import http.server
import ipaddress
import json
import socket
import sys
import threading
import time
import traceback
import urllib.parse
import webbrowser

from flexlink import cli
from flexlink.base.errors import InputError, NumericalError
from flexlink.explorer.compute import NUMERICAL
from flexlink.explorer.service import App, ClientError

HOST, PORT = "127.0.0.1", 8050
MAX_BODY = 16 * 1024  # bytes of a request body
SOCKET_TIMEOUT = 30.0  # seconds a connection may stay silent while the server writes
REQUEST_S = 10.0  # seconds a connection has to send a request (its headers and body)
MAX_CONNECTIONS = 32  # connections served at once, a thread each
HEADERS = {
    "Content-Security-Policy": "default-src 'self'; img-src 'self' data: blob:; style-src 'self'; "
                               "script-src 'self'; connect-src 'self'; frame-ancestors 'none'",
    "X-Content-Type-Options": "nosniff",
    "Referrer-Policy": "no-referrer",
    "Cache-Control": "no-store",
}
_BUSY = b'{"error":{"field":null,"message":"too many connections at once: try again soon"}}'
BUSY = (b"HTTP/1.1 503 Service Unavailable\r\nContent-Type: application/json\r\nConnection: close\r\n"
        b"Content-Length: %d\r\n\r\n%s" % (len(_BUSY), _BUSY))


def frame(head, blob):
    """``uint32 n`` (little-endian), ``n`` bytes of the JSON ``head`` (padded with spaces so that the
    floats start at a multiple of 4), then ``blob``."""
    text = json.dumps(head, allow_nan=False, separators=(",", ":")).encode()
    text += b" " * (-(4 + len(text)) % 4)
    return len(text).to_bytes(4, "little") + text + blob


def is_loopback(host):
    """Whether ``host`` (a name or an address) is this machine only."""
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host.strip("[]")).is_loopback
    except ValueError:
        return False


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

    def handle_one_request(self):
        self.server.awaiting(self.connection, True)  # the request must be in within REQUEST_S
        try:
            super().handle_one_request()
        finally:
            self.server.awaiting(self.connection, False)

    def do_GET(self):
        self.server.awaiting(self.connection, False)
        self._guard(self._get)

    def do_POST(self):
        self._guard(self._post)

    def log_message(self, format, *args):  # quiet: the page is the log
        pass

    def _guard(self, handle):
        try:
            self._check_host()
            self._check_origin()
            handle()
        except ClientError as err:
            self._json(err.status, dict(error=dict(field=None, message=str(err))))
        except InputError as err:  # a check across fields names several: the page marks the first
            field = err.field[0] if isinstance(err.field, (tuple, list)) else err.field
            self._json(400, dict(error=dict(field=field, message=cli.message(err))))
        except NumericalError as err:  # a solve that fails, or a check of the settings that computes (an equilibrium)
            self._json(422, dict(error=dict(field=None, message=str(err), status=err.status)))
        except NUMERICAL as err:  # the same, raised by numpy or Python (a warning turned error included)
            message = f"numerical_error: {type(err).__name__}: {err}"
            self._json(422, dict(error=dict(field=None, message=message, status="numerical_error")))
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

    def _check_origin(self):
        """A request that a page sends says where the page came from (``Origin``): it must be this server's
        own page, ``http://`` and the ``Host`` the request is addressed to. Without ``Origin`` (a link, a
        script outside a browser) the request goes on."""
        origin = self.headers.get("Origin")
        if origin is not None and origin.lower() != "http://" + (self.headers.get("Host") or "").lower():
            self.close_connection = True
            raise ClientError(403, "the request comes from another site's page (Origin)")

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
        if path not in ("/api/solve", "/api/plan", "/api/toml"):
            self._drain()
            raise ClientError(404, "not found")
        request = self._body()
        app = self.server.app
        if path == "/api/solve":
            status, head, blob = app.solve(request)
            if blob is None:
                return self._json(status, head)
            return self._send(status, frame(head, blob), "application/octet-stream")
        if path == "/api/plan":
            return self._json(200, app.plan(request))
        name, text = app.toml(request)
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

    def _read(self, length):
        data = self.rfile.read(length)
        self.server.awaiting(self.connection, False)
        if len(data) < length:  # closed (or cut off at REQUEST_S) before the whole body came
            self.close_connection = True
            raise ClientError(400, "the body ended before its Content-Length")
        return data

    def _drain(self):
        try:
            length = self._length()
        except ClientError:
            return
        self._read(length)

    def _body(self):
        """The request's JSON object (bounded in size)."""
        data = self._read(self._length())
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
    """A thread per connection, at most ``MAX_CONNECTIONS`` at once; ``app`` and the ``Host`` names it
    answers (``None``: any). ``awaiting`` tracks the connections whose request is not in yet, and the
    serving loop closes those past ``REQUEST_S``."""

    daemon_threads = True
    request_queue_size = 64

    def __init__(self, host, port, app, allow_remote=False, max_connections=MAX_CONNECTIONS,
                 request_s=REQUEST_S):
        self.address_family = socket.AF_INET6 if ":" in host else socket.AF_INET
        super().__init__((host, port), Handler)
        self.app = app
        self.url = f"http://{f'[{host}]' if ':' in host else host}:{self.server_port}/"
        names = {host, "localhost", "127.0.0.1", "[::1]"} if is_loopback(host) and not allow_remote else None
        self.allowed_hosts = None if names is None else {f"{n}:{self.server_port}" for n in names}
        self.request_s = request_s
        self._slots = threading.BoundedSemaphore(max_connections)
        self._deadlines = {}  # connection -> when its request must be in
        self._holding = set()  # connections that hold a slot
        self._lock = threading.Lock()

    def awaiting(self, connection, waiting):
        """Start (``waiting``) or stop the clock of ``connection``'s request."""
        with self._lock:
            if waiting:
                self._deadlines[connection] = time.monotonic() + self.request_s
            else:
                self._deadlines.pop(connection, None)

    def service_actions(self):
        """Called by ``serve_forever`` every ``poll_interval``: close the connections past their deadline (the
        handler's blocked read then ends)."""
        now = time.monotonic()
        with self._lock:
            late = [c for c, deadline in self._deadlines.items() if deadline < now]
            for connection in late:
                del self._deadlines[connection]
        for connection in late:
            try:
                connection.shutdown(socket.SHUT_RDWR)
            except OSError:
                pass

    def process_request(self, request, client_address):
        if not self._slots.acquire(blocking=False):  # answered and closed here, without a thread
            try:
                request.settimeout(1.0)
                request.sendall(BUSY)
            except OSError:
                pass
            self.shutdown_request(request)
            return
        with self._lock:
            self._holding.add(request)
        try:
            super().process_request(request, client_address)
        except BaseException:  # no thread took it (or Ctrl-C came first): its slot is free again
            self._free(request)
            raise

    def process_request_thread(self, request, client_address):
        try:
            super().process_request_thread(request, client_address)
        finally:
            self.awaiting(request, False)
            self._free(request)

    def _free(self, request):
        """Give back ``request``'s slot, once (the thread and a Ctrl-C may both try)."""
        with self._lock:
            held = request in self._holding
            self._holding.discard(request)
        if held:
            self._slots.release()

    def handle_error(self, request, client_address):  # a connection's failure ends that connection only
        print(f"explorer: a request from {client_address[0]} failed: {sys.exc_info()[1]!r}", file=sys.stderr)


def start(host=HOST, port=PORT, allow_remote=False, available=None, **limits):
    """A ``Server`` listening on ``host:port`` (port 0: any free one), not yet serving (``limits``:
    ``max_connections``, ``request_s``). Raises ``InputError`` for a host that is not a loopback address
    without ``allow_remote``, or one it cannot listen on."""
    if not is_loopback(host) and not allow_remote:
        raise InputError(f"--host: {host} is not a loopback address; the explorer serves this machine only "
                         f"unless --allow-remote is given")
    if not 0 <= port <= 65535:
        raise InputError(f"--port must be between 0 and 65535, got {port}")
    app = App(available)
    try:
        return Server(host, port, app, allow_remote, **limits)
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
