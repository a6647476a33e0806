"""icemap: texture, colour and anomaly mapping for under-ice video.

The per-frame algorithms of "Automatic Texture and Anomaly Mapping in Under-ice Video Datasets"
live in :mod:`icemap.core`; the most used names are importable from here.
"""

__version__ = "0.1.0"

from icemap.config import AnalysisConfig, load_config  # noqa: E402
from icemap.errors import ConfigError, IcemapError, InputError, NavigationError  # noqa: E402

__all__ = [
    "AnalysisConfig",
    "ConfigError",
    "FrameResult",
    "IcemapError",
    "InputError",
    "NavigationError",
    "analyze_frame",
    "load_config",
    "__version__",
]


def __getattr__(name):
    # The core pulls in OpenCV and numba; load it only when a caller asks for it.
    if name in ("analyze_frame", "FrameResult"):
        from icemap.core import frame

        return getattr(frame, name)
    raise AttributeError(f"module 'icemap' has no attribute {name!r}")
