"""The one exception type for mistakes a user can fix.

Every error caused by the user's input — arguments, scenario files, data files, checkpoints,
configs, output folders — is a :class:`CoblError` (or a subclass). The command line prints
those as one ``cobl: error: ...`` line and exits 2; any other exception is a bug in cobl and
keeps its traceback (exit 1). Subclasses that used to be ``ValueError`` / ``FileNotFoundError``
still derive from them, so library callers catching those keep working.
"""

from __future__ import annotations


class CoblError(Exception):
    """A user-fixable error; the message names the offending option, file or field."""


class ConfigError(CoblError, ValueError):
    """An invalid option value, config field or combination of options."""


class OutputError(CoblError, OSError):
    """An output folder that cannot be written (a file, under a file, unwritable, or not empty)."""
