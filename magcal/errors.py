"""Exceptions with a message a user can act on.

Every error raised for bad input says what is wrong and what to do about it. The command
line maps :class:`InputError` to exit status 2 and :class:`CalibrationRefused` to 3; the GUI
shows the message as it is.
"""


class MagcalError(Exception):
    """Base class: ``str(err)`` is a complete, user-facing sentence."""

    exit_status = 1


class InputError(MagcalError):
    """Bad input: a malformed file, a wrong option, an unreadable port (exit status 2)."""

    exit_status = 2


class DeviceError(InputError):
    """A sensor unit refused or did not answer (a NAK, an error reply, silence during its
    connect handshake); exit status 2 like other input the user must fix."""


class CalibrationRefused(MagcalError):
    """The data cannot give a trustworthy calibration (exit status 3).

    ``cause`` is a short machine-readable tag (e.g. ``"single-axis-rotation"``,
    ``"divergence"``); the message names the cause and the remedy.
    """

    exit_status = 3

    def __init__(self, message: str, cause: str = "refused"):
        super().__init__(message)
        self.cause = cause


class MagcalWarning(UserWarning):
    """Something the user should know about that does not stop the job."""
