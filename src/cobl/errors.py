"""The one exception type for mistakes a user can fix.

Every error caused by the user's input — arguments, scenario files, data files, checkpoints,
configs, output folders — is a :class:`CoblError` (or a subclass). The command line prints
those as one ``cobl: error: ...`` line and exits 2; any other exception is a bug in cobl and
keeps its traceback (exit 1). Subclasses that used to be ``ValueError`` / ``FileNotFoundError``
still derive from them, so library callers catching those keep working. A message quotes the
offending value through :func:`quoted`, so that a huge value (a long string, a YAML alias bomb)
cannot make a huge message.
"""

from __future__ import annotations

import reprlib

QUOTE_LENGTH = 80  # characters of a value quoted in a message

_REPR = reprlib.Repr()
_REPR.maxlevel, _REPR.maxstring, _REPR.maxlong, _REPR.maxother = 3, 60, 40, 60


def quoted(value) -> str:
    """``repr(value)`` shortened to at most :data:`QUOTE_LENGTH` characters, for messages; it
    looks at a bounded part of ``value`` only (a few elements of a few levels)."""
    try:
        text = _REPR.repr(value)
    except (ValueError, RecursionError):  # an int beyond str()'s digit limit
        text = f"<{type(value).__name__}>"
    return text if len(text) <= QUOTE_LENGTH else text[: QUOTE_LENGTH - 3] + "..."


class CoblError(Exception):
    """A user-fixable error; the message names the offending option, file or field."""


class ConfigError(CoblError, ValueError):
    """An invalid option value, config field or combination of options."""


class OutputError(CoblError, OSError):
    """An output folder that cannot be written (a file, under a file, unwritable, or not empty)."""


class OptionError(ConfigError):
    """A bad value of one planner option, which is both a keyword of the planners and a flag of
    the command line: ``option`` the keyword (``steps``, ``warm_start``, ``guidance``), ``key`` a
    field within it (``dcbf_alpha`` of the guidance) or ``None``, ``detail`` what is wrong
    (``"must be in [0, 1], got 2"``). ``str()`` names the keyword (``guidance.dcbf_alpha must
    be ...``), :meth:`flag_message` the flag (``--guidance dcbf_alpha must be ...``)."""

    def __init__(self, option: str, detail: str, key: str | None = None) -> None:
        super().__init__(option, detail, key)  # the arguments, so that the error survives pickling
        self.option, self.detail, self.key = option, detail, key

    def __str__(self) -> str:
        return f"{self.option}{'' if self.key is None else '.' + self.key} {self.detail}"

    def flag_message(self) -> str:
        return f"--{self.option.replace('_', '-')}{'' if self.key is None else ' ' + self.key} {self.detail}"
