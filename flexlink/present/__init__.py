"""Presentation: the figures, the animation, REPORT.md and what the scripts print."""
