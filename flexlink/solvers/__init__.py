"""Solvers on the course's model: Newton's method, the Kalman filter, the IPOPT reference, the non-linear
MPC."""
