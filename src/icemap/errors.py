"""The exception tree of icemap: every error a user can cause is an ``IcemapError``.

The command line turns these into one line on stderr and exit status 2; anything else is a bug.
"""


class IcemapError(Exception):
    """Root of all icemap errors caused by input, configuration or environment."""


class InputError(IcemapError, ValueError):
    """An input (frame, image, video, mask, table) is missing, unreadable or malformed."""


class VideoError(InputError, OSError):
    """A video file cannot be opened or decoded."""


class NavigationError(InputError):
    """A navigation log is malformed or does not fit the video."""


class ConfigError(IcemapError, ValueError):
    """A configuration key is unknown or a value is out of its allowed range."""


class OutputError(IcemapError, OSError):
    """The output folder cannot be used as asked (exists, not writable, belongs to another run)."""
