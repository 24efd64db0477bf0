"""An explorer server in a thread of the test process, and plain HTTP calls to it (helpers of the explorer's
test modules; a conftest.py here would shadow tests/conftest.py)."""

import http.client
import json
import threading

from flexlink.explorer import server as server_mod


def running(**options):
    """A generator for a fixture: a running explorer on a free loopback port, stopped afterwards."""
    srv = server_mod.start("127.0.0.1", 0, **options)
    thread = threading.Thread(target=srv.serve_forever, kwargs=dict(poll_interval=0.05), daemon=True)
    thread.start()
    yield srv
    srv.shutdown()
    srv.server_close()
    srv.app.close()


def request(srv, method, path, body=None, headers=None):
    """``(status, headers, body bytes)`` of one request on a new connection."""
    host, port = srv.server_address[:2]
    conn = http.client.HTTPConnection(host, port, timeout=120)
    try:
        conn.request(method, path, body=body, headers=headers or {})
        response = conn.getresponse()
        return response.status, dict(response.getheaders()), response.read()
    finally:
        conn.close()


def post(srv, path, obj):
    """POST ``obj`` as JSON: ``(status, headers, body bytes)``."""
    return request(srv, "POST", path, json.dumps(obj).encode(), {"Content-Type": "application/json"})


def unframe(data):
    """The head of a result frame, with its time series as float32 lists under ``"arrays"``."""
    import numpy as np

    n = int.from_bytes(data[:4], "little")
    head = json.loads(data[4 : 4 + n])
    floats = np.frombuffer(data[4 + n :], dtype="<f4")
    head["arrays"] = {k: floats[o : o + c] for k, (o, c) in head["result"].get("arrays", {}).items()}
    return head


def solve(srv, settings, stage, client=None, seq=0):
    """``(status, head)`` of ``POST /api/solve`` (the head of a frame, or the JSON of an error)."""
    status, headers, data = post(srv, "/api/solve", dict(settings=settings, stage=stage, client=client, seq=seq))
    if headers.get("Content-Type") == "application/octet-stream":
        return status, unframe(data)
    return status, json.loads(data)
