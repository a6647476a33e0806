"""Fixtures of the CLI tests: the tiny mission (tests/missions.py)."""

from missions import mission  # noqa: F401  (a fixture)
