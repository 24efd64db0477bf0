"""The explorer: a local web page that re-solves Tasks 2 to 4 as the user types and animates the arm.

``fields`` lists its inputs (one per setting of the scripts, parsed and worded as the command line does),
``compute`` turns a configuration into the page's results with the library's own functions, cached by the
configuration's fingerprint, ``worker`` runs them one at a time and drops superseded ones, ``server`` is the
HTTP front (loopback by default, every request bounded), ``static/`` the page. See docs/architecture.md,
"The explorer".
"""
