"""The project's one exception tree.

Every error a user can cause is a :class:`TwinslamError`; each part of the project raises its own
subclass so that a caller can tell where a problem came from.  Messages name the file, field or
topic and what was wrong with it.
"""

from __future__ import annotations


class TwinslamError(Exception):
    """Base of every error twinslam raises on purpose."""


class ConfigError(TwinslamError):
    """A configuration file or value is malformed (names the file and the field)."""


class InputError(TwinslamError):
    """Data handed to a part is invalid (NaN, negative range, non-PD covariance, ...)."""


class SourceError(TwinslamError):
    """A bag, dataset or recording cannot be read (names the file and the problem)."""


class BrokenError(TwinslamError):
    """A part cannot go on (its state is lost): the run drops it at once instead of counting
    a refused update.  Raised together with the part's own subclass."""
