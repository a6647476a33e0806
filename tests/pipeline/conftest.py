"""Fixtures of the pipeline tests: the overlaid clip (tests/missions.py; the tiny mission is
the root conftest's)."""

from missions import overlaid  # noqa: F401  (a fixture)
