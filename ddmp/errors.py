"""Exceptions that the command line turns into one line and exit code 2."""


class DDMPError(Exception):
    """Base class of every error that is the user's to fix (bad input, bad config, a diverged fit)."""


class InputError(DDMPError, ValueError):
    """A mesh, ground truth or config file that cannot be used; the message names the file."""


class FitError(DDMPError, RuntimeError):
    """The fit itself failed (e.g. the loss became NaN); nothing is written."""
