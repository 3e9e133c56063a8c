"""argparse value types shared by the ``cobl`` subcommands: each turns one option string into
a checked value or raises ``argparse.ArgumentTypeError`` with the reason (argparse prefixes the
option's name); and the option pair several subcommands share (:func:`add_device_options`)."""

from __future__ import annotations

import argparse
import math


def names(text: str) -> list[str]:
    """``"a, b,c"`` -> ``["a", "b", "c"]``; at least one name."""
    out = [n.strip() for n in text.split(",") if n.strip()]
    if not out:
        raise argparse.ArgumentTypeError("needs at least one planner name")
    return out


def _int_at_least(text: str, low: int, what: str) -> int:
    try:
        value = int(text)
    except ValueError:
        value = low - 1
    if value < low:
        raise argparse.ArgumentTypeError(f"expected {what}, got {text!r}")
    return value


def positive_int(text: str) -> int:
    return _int_at_least(text, 1, "a positive integer")


def non_negative_int(text: str) -> int:
    return _int_at_least(text, 0, "an integer >= 0")


def finite_float(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        value = math.nan
    if not math.isfinite(value):
        raise argparse.ArgumentTypeError(f"expected a finite number, got {text!r}")
    return value


def seed(text: str) -> int:
    """An integer seed by :func:`cobl.options.check_seed`, the planners' rule."""
    from cobl.options import check_seed  # cobl.options builds its flags from these types

    try:
        return check_seed(int(text))
    except ValueError:  # not an integer, or a ConfigError of check_seed
        raise argparse.ArgumentTypeError(f"expected an integer in [0, 2**32), got {text!r}") from None


def add_device_options(group) -> None:
    """``--device`` and ``--precision`` of the diffusion planners (:mod:`cobl.devices`) on an
    argparse parser or group; both default to ``None`` (the planner's own default)."""
    from cobl.devices import DEVICE_CHOICES, PRECISIONS

    group.add_argument("--device", choices=DEVICE_CHOICES, default=None,
                       help="where the network runs (default cpu; auto: CUDA when present); noise is drawn on the CPU "
                            "either way, so devices differ only by rounding")
    group.add_argument("--precision", choices=tuple(PRECISIONS), default=None,
                       help="the network's forward pass under CUDA autocast (default fp32; bf16/fp16 need CUDA)")
