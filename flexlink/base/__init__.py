"""The base layer: the kinds of error, compiled calls, atomic files and workers. Imports nothing of the
project."""
