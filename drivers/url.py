"""Driver URL parts and the option converters the backends declare their options with.

A backend module owns its ``OPTIONS`` table (URL option -> constructor keyword and converter)
and its defaults (the constructor's); :mod:`drivers.registry` only splits the URL, checks each
option against the backend's table and hands the converted keywords over.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

FORMATS = ("kvh1750", "fogq")
GYRO_OUTPUTS = ("rate", "delta")


@dataclass(frozen=True)
class Option:
    """One URL option: the constructor ``keyword`` it sets and how its text converts."""

    keyword: str
    convert: Callable[[str], Any]


def number(name: str, lo: float = 0.0) -> Callable[[str], float]:
    def conv(v: str) -> float:
        try:
            x = float(v)
        except ValueError:
            raise ValueError(f"option {name}={v!r} is not a number") from None
        if not x > lo:
            raise ValueError(f"option {name}={v!r} must be > {lo:g}")
        return x

    return conv


def integer(name: str) -> Callable[[str], int]:
    def conv(v: str) -> int:
        try:
            return int(v)
        except ValueError:
            raise ValueError(f"option {name}={v!r} is not an integer") from None

    return conv


def choice(name: str, allowed: tuple[str, ...]) -> Callable[[str], str]:
    def conv(v: str) -> str:
        if v not in allowed:
            raise ValueError(f"option {name}={v!r}; allowed: {', '.join(allowed)}")
        return v

    return conv


def flag(name: str) -> Callable[[str], bool]:
    """``0`` or ``1``."""
    conv = choice(name, ("0", "1"))
    return lambda v: conv(v) == "1"


def speed_or_max(v: str) -> float | None:
    """``max`` (None: as fast as possible) or a positive factor."""
    return None if v == "max" else number("speed")(v)


def text(v: str) -> str:
    return v


@dataclass(frozen=True)
class ParsedUrl:
    scheme: str
    host: str  # can: interface; replay/serial: part of the path
    path: str
    options: dict[str, Any]  # URL option name -> converted value
    keywords: dict[str, Any]  # constructor keyword -> converted value (the same options)
