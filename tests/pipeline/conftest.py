"""Fixtures of the pipeline tests: the tiny mission and the overlaid clip (tests/missions.py)."""

from missions import mission, overlaid  # noqa: F401  (fixtures)
