"""flexlink: the library behind the course's files at the root of the repository.

One sub-package per layer, each importing only the layers below it (``docs/architecture.md``):
``base`` (errors, compiled calls, workers), then the course's core files at the root
(``dynamics``, ``equilibrium``, ``reference_curve``, ``cost``, ``ltv_solver_LQR``,
``solver_MPC``), then ``solvers``, ``loop``, ``app``, ``present`` and ``cli``.
"""
