"""Property-based tests of the explorer's ``/api/solve``: any body, any key, any text, never a 500.

A request whose settings the configuration accepts is solved (200, or 422 with the numerical failure's one
line); one it refuses gets 400 with the command line's one line naming the field; a body that is not a
request at all gets a 4xx. The keys come from the page's own fields (``fields.GROUPS``), so new fields are
drawn too. Every drawn request keeps Task 2 short (``task2.T`` = 1 s unless drawn), so that the examples
cost milliseconds.
"""

import json

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from served import post, running, solve

from flexlink.explorer import fields

KEYS = sorted({key for _, keys in fields.GROUPS for key in keys})
TEXTS = st.one_of(st.text(max_size=12), st.sampled_from(["nan", "inf", "-inf", "1e308", "-1e308", "1e-320", "0",
                                                          "-1", "", "1,2", "1,2,3,4", "report", "random", "true",
                                                          "nonlinear", "1e12", "1e13", "3", "0.5"]),
                  st.floats(allow_nan=True).map(repr), st.integers(-10**12, 10**12).map(str))
ANY_JSON = st.recursive(st.one_of(st.none(), st.booleans(), st.floats(allow_nan=False), st.text(max_size=6),
                                  st.integers(-10**6, 10**6)),
                        lambda inner: st.one_of(st.lists(inner, max_size=3),
                                                st.dictionaries(st.text(max_size=8), inner, max_size=3)),
                        max_leaves=8)
DRAWS = settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow,
                                                                        HealthCheck.function_scoped_fixture])


@pytest.fixture(scope="module")
def explorer():
    yield from running()


def one_line(message):
    return isinstance(message, str) and "\n" not in message and "Traceback" not in message


@DRAWS
@given(st.dictionaries(st.sampled_from(KEYS), TEXTS, min_size=1, max_size=3),
       st.sampled_from(["task2", "tracking"]))
def test_drawn_settings_are_solved_or_refused_in_one_line(explorer, settings_, stage):
    settings_ = {"task2.T": "1", "tracker": "tvlqr", **settings_}
    status, body = solve(explorer, settings_, stage)
    assert status in (200, 400, 422), (settings_, status, body)
    if status != 200:
        error = body["error"]
        assert one_line(error["message"]), error
        if status == 400 and error.get("field") is not None:
            assert error["field"] in KEYS or error["field"].split(".")[0] in ("params", "task2", "mpc",
                                                                               "tracking", "newton", "task1")


@DRAWS
@given(ANY_JSON)
def test_any_json_body_gets_an_answer_that_is_not_a_500(explorer, body):
    status, _, data = post(explorer, "/api/solve", body)
    assert 200 <= status < 500, (body, status, data[:200])
    if status >= 400:
        assert one_line(json.loads(data)["error"]["message"])
