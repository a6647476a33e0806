"""Fixtures of the report tests: the synthetic output folder (tests/report_outputs.py)."""

from report_outputs import fast_features, geo_out, local_out  # noqa: F401  (fixtures)
