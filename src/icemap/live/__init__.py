"""``icemap live``: frames scored as a vehicle streams them, the tables growing on disk, an
optional dashboard, and the run finished as ``icemap analyze`` finishes one (docs/live.md).

>>> from icemap.live import LiveOptions, run_live
>>> run_live("udp://0.0.0.0:5000", "dive-live",
...          options=LiveOptions(duration_s=600))        # doctest: +SKIP
"""

from icemap.live.loop import LiveOptions, LiveRun, run_live

__all__ = ["LiveOptions", "LiveRun", "run_live"]
