"""The closed loop: the nominal and its linearization, simulation on the non-linear plant, and metrics."""
