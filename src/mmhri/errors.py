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


class InvalidConfig(MmhriError, ValueError):
    """A configuration value out of its range (a ValueError too, for code that validates values)."""


def check_fields(obj: object, checks: dict[str, bool]) -> None:
    """Validate a configuration on construction: `checks` maps field names to whether each holds;
    the first that does not is one line (`TrainConfig: invalid lr = -1.0`)."""
    bad = next((name for name, ok in checks.items() if not ok), None)
    if bad is not None:
        raise InvalidConfig(f"{type(obj).__name__}: invalid {bad} = {getattr(obj, bad)!r}")
