"""User-facing errors.

Anything a user can cause (a bad file, a bad config, an unwritable path) raises `MmhriError`
with a one-line message; the CLI prints it and exits with status 2, never a traceback.
"""


class MmhriError(Exception):
    """An error the user caused and can fix; its message is one line."""


class ConfigError(MmhriError):
    """A chirp configuration that cannot be parsed or that the hardware cannot run."""


class CaptureError(MmhriError):
    """A capture file that does not match its configuration."""
