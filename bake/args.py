"""Argument types shared by the command-line tools (`bake`, `preview`): each parses one value
or says why not, which argparse prints as a usage error."""

from __future__ import annotations

import argparse
import re


def image_size(text):
    try:
        w, h = (int(x) for x in text.lower().split("x"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected WxH, got {text!r}") from None
    if w < 1 or h < 1:
        raise argparse.ArgumentTypeError(f"image size must be positive, got {text!r}")
    return w, h


def _int_at_least(text, least, what):
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected an integer, got {text!r}") from None
    if value < least:
        raise argparse.ArgumentTypeError(f"must be {what}, got {value}")
    return value


def positive_int(text):
    return _int_at_least(text, 1, "positive")


def cone(text):
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected degrees, got {text!r}") from None
    if not 0 <= value < 90:
        raise argparse.ArgumentTypeError(f"cone half-angle must be in [0, 90), got {value}")
    return value


def positive_length(text):
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
    if not value > 0 or value == float("inf"):
        raise argparse.ArgumentTypeError(f"must be a positive length, got {text!r}")
    return value


def whole_count(text):
    """A positive whole number; 1e8 and 100000000 alike (budgets are orders of magnitude)."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
    if not (value >= 1 and value < float("inf") and value.is_integer()):
        raise argparse.ArgumentTypeError(f"must be a positive whole number, got {text!r}")
    return int(value)


def count(text):
    """A whole number >= 0 (0 turns a feature off)."""
    return _int_at_least(text, 0, "0 or more")


PRIM_PATH = re.compile(r"(/[A-Za-z_]\w*(\[\d+\])?)+")


def prim_path(text):
    """An absolute USD prim path (`/set/cam`; a point instance's `/set/rigs[2]/cam`)."""
    if not PRIM_PATH.fullmatch(text):
        raise argparse.ArgumentTypeError(f"expected a prim path such as /set/cam, got {text!r}")
    return text
