"""Value types of the command-line options, shared by every subcommand.

Each turns one option's text into a value or raises
``argparse.ArgumentTypeError`` with a message that names the text.
"""

from __future__ import annotations

import argparse


def positive_int(text: str) -> int:
    """A whole number ≥ 1; ``1e6`` is accepted."""
    try:
        value = int(float(text)) if "e" in text.lower() else int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"'{text}' is not a whole number") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"'{text}' must be at least 1")
    return value


def non_negative_float(text: str) -> float:
    """A number ≥ 0."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"'{text}' is not a number") from None
    if not value >= 0:
        raise argparse.ArgumentTypeError(f"'{text}' must be >= 0")
    return value
