"""Open a driver by URL.  The scheme picks a backend module, imported lazily (as python-can's
interface table and pyserial's ``serial_for_url`` do), so e.g. a missing CAN library only
fails when a ``can://`` URL is opened.

    serial:///dev/ttyUSB0?format=kvh1750&baud=921600[&gyro=rate|delta&rate=1000]
    can://socketcan/can0?dbc=PATH[&rate=1000&bitrate=500000]
    can://virtual/NAME[?rate=1000]
    sim://?format=kvh1750&rate=1000&plan=standard&speed=1&seed=N   (a pty device + serial driver)
    sim://?transport=can&rate=1000&speed=1                           (a virtual-bus CAN device)
    replay://PATH?format=kvh1750|fogq|can&speed=max|1|...             (.asc/.blf imply format=can)

Unknown schemes and options raise ValueError naming what is allowed.
"""

from __future__ import annotations

import importlib
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any
from urllib.parse import parse_qsl, unquote, urlsplit

from drivers.base import Driver

FORMATS = ("kvh1750", "fogq")
GYRO_OUTPUTS = ("rate", "delta")


def _float(name: str, lo: float = 0.0) -> Callable[[str], float]:
    def conv(v: str) -> float:
        try:
            x = float(v)
        except ValueError:
            raise ValueError(f"option {name}={v!r} is not a number") from None
        if not x > lo:
            raise ValueError(f"option {name}={v!r} must be > {lo:g}")
        return x

    return conv


def _int(name: str) -> Callable[[str], int]:
    def conv(v: str) -> int:
        try:
            return int(v)
        except ValueError:
            raise ValueError(f"option {name}={v!r} is not an integer") from None

    return conv


def _choice(name: str, allowed: tuple[str, ...]) -> Callable[[str], str]:
    def conv(v: str) -> str:
        if v not in allowed:
            raise ValueError(f"option {name}={v!r}; allowed: {', '.join(allowed)}")
        return v

    return conv


def _speed(v: str) -> float | None:
    """``max`` (None: as fast as possible) or a positive factor."""
    return None if v == "max" else _float("speed")(v)


_COMMON = {
    "rate": _float("rate"),
    "gyro": _choice("gyro", GYRO_OUTPUTS),
    "drift_limit_ppm": _float("drift_limit_ppm"),
}

# scheme -> (backend module, factory function, option converters)
_SCHEMES: dict[str, tuple[str, str, dict[str, Callable[[str], Any]]]] = {
    "serial": (
        "drivers.serial_driver",
        "from_url",
        {**_COMMON, "format": _choice("format", FORMATS), "baud": _int("baud"),
         "block": _float("block"), "exclusive": _choice("exclusive", ("0", "1"))},
    ),
    "can": (
        "drivers.can_driver",
        "from_url",
        {"rate": _float("rate"), "dbc": str, "bitrate": _int("bitrate"),
         "drift_limit_ppm": _float("drift_limit_ppm")},
    ),
    "sim": (
        "drivers.sim_driver",
        "from_url",
        {**_COMMON, "format": _choice("format", FORMATS), "baud": _int("baud"),
         "plan": str, "speed": _float("speed"), "seed": _int("seed"),
         "transport": _choice("transport", ("serial", "can"))},
    ),
    "replay": (
        "drivers.replay",
        "from_url",
        {**_COMMON, "format": _choice("format", (*FORMATS, "can")), "speed": _speed,
         "dbc": str, "block": _float("block")},
    ),
}


@dataclass(frozen=True)
class ParsedUrl:
    scheme: str
    host: str  # can: interface; replay/serial: part of the path
    path: str
    options: dict[str, Any]


def parse_url(url: str) -> ParsedUrl:
    """Split and validate a driver URL (no device is touched)."""
    parts = urlsplit(url)
    scheme = parts.scheme.lower()
    if scheme not in _SCHEMES:
        raise ValueError(
            f"driver URL {url!r}: unknown scheme {scheme!r}; allowed: "
            + ", ".join(f"{s}://" for s in _SCHEMES)
        )
    _, _, conv = _SCHEMES[scheme]
    opts: dict[str, Any] = {}
    for key, value in parse_qsl(parts.query, keep_blank_values=True, strict_parsing=False):
        if key not in conv:
            raise ValueError(
                f"driver URL {url!r}: unknown option {key!r} for {scheme}://; "
                f"allowed: {', '.join(sorted(conv))}"
            )
        if key in opts:
            raise ValueError(f"driver URL {url!r}: option {key!r} given twice")
        try:
            opts[key] = conv[key](value)
        except ValueError as err:
            raise ValueError(f"driver URL {url!r}: {err}") from None
    return ParsedUrl(scheme, unquote(parts.netloc), unquote(parts.path), opts)


def open_driver(url: str, **kwargs: Any) -> Driver:
    """Open the driver a URL names.  Keyword arguments go to the backend's factory (e.g.
    ``faults=`` for ``sim://``)."""
    p = parse_url(url)
    modname, factory, _ = _SCHEMES[p.scheme]
    mod = importlib.import_module(modname)
    return getattr(mod, factory)(url, p, **kwargs)


def schemes() -> tuple[str, ...]:
    return tuple(_SCHEMES)
