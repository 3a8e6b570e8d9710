"""The error taxonomy: every failure a user can cause or meet is a :class:`FollowError`.

Each error carries *what is wrong* and *what to do*; the CLI renders it as one line and exits with code 1.
"""

from __future__ import annotations


class FollowError(Exception):
    """Base of every user-facing failure.

    Args:
        what: what is wrong, in the user's terms (a file, a key, a host).
        fix: what the user can do about it; rendered after the problem.
    """

    exit_code = 1

    def __init__(self, what: str, fix: str = "") -> None:
        super().__init__(what)
        self.what = what
        self.fix = fix

    def one_line(self) -> str:
        """The message as one line: ``what — fix``."""
        text = " ".join(self.what.split())
        if self.fix:
            text += " — " + " ".join(self.fix.split())
        return text

    def __str__(self) -> str:
        return self.one_line()


class ConfigError(FollowError):
    """A profile, an override or an option is invalid (names the dotted key)."""


class DeviceError(FollowError):
    """A camera or robot is missing, unreachable, or refused what was asked."""


class RecordingError(FollowError):
    """A recording, run or reference file cannot be read or written."""


class SafetyError(FollowError):
    """A command would leave the safety envelope, or the robot reported a safety stop."""
