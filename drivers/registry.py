"""Open a driver by URL.  The scheme picks a backend module, imported lazily (as python-can's
interface table and pyserial's ``serial_for_url`` do), so e.g. a missing CAN library only
fails when a ``can://`` URL is parsed or opened.

    serial:///dev/ttyUSB0?format=kvh1750&baud=921600[&gyro=rate|delta&rate=1000]
    can://socketcan/can0?dbc=PATH[&rate=1000&bitrate=500000]
    can://virtual/NAME[?rate=1000]
    sim://?format=kvh1750&rate=1000&plan=standard&speed=1&seed=N   (a pty device + serial driver)
    sim://?transport=can&rate=1000&speed=1                           (a virtual-bus CAN device)
    replay://PATH?format=kvh1750|fogq|can&speed=max|1|...             (.asc/.blf imply format=can)

Each backend declares its options (``OPTIONS``: URL name -> constructor keyword, converter)
and keeps its defaults in its constructor, once.  Unknown schemes and options raise
ValueError naming what is allowed.
"""

from __future__ import annotations

import importlib
from types import ModuleType
from typing import Any
from urllib.parse import parse_qsl, unquote, urlsplit

from drivers.base import Driver
from drivers.url import FORMATS, GYRO_OUTPUTS, Option, ParsedUrl

__all__ = ["FORMATS", "GYRO_OUTPUTS", "ParsedUrl", "open_driver", "parse_url", "schemes"]

# scheme -> backend module; each module has OPTIONS (dict[str, Option]) and from_url().
_SCHEMES: dict[str, str] = {
    "serial": "drivers.serial_driver",
    "can": "drivers.can_driver",
    "sim": "drivers.sim.driver",
    "replay": "drivers.replay",
}


def _backend(scheme: str) -> ModuleType:
    return importlib.import_module(_SCHEMES[scheme])


def parse_url(url: str) -> ParsedUrl:
    """Split and validate a driver URL (no device is touched)."""
    parts = urlsplit(url)
    scheme = parts.scheme.lower()
    if scheme not in _SCHEMES:
        raise ValueError(
            f"driver URL {url!r}: unknown scheme {scheme!r}; allowed: "
            + ", ".join(f"{s}://" for s in _SCHEMES)
        )
    table: dict[str, Option] = _backend(scheme).OPTIONS
    opts: dict[str, Any] = {}
    for key, value in parse_qsl(parts.query, keep_blank_values=True, strict_parsing=False):
        if key not in table:
            raise ValueError(
                f"driver URL {url!r}: unknown option {key!r} for {scheme}://; "
                f"allowed: {', '.join(sorted(table))}"
            )
        if key in opts:
            raise ValueError(f"driver URL {url!r}: option {key!r} given twice")
        try:
            opts[key] = table[key].convert(value)
        except ValueError as err:
            raise ValueError(f"driver URL {url!r}: {err}") from None
    keywords = {table[k].keyword: v for k, v in opts.items()}
    return ParsedUrl(scheme, unquote(parts.netloc), unquote(parts.path), opts, keywords)


def open_driver(url: str, **kwargs: Any) -> Driver:
    """Open the driver a URL names.  Keyword arguments go to the backend's factory (e.g.
    ``faults=`` for ``sim://``)."""
    p = parse_url(url)
    drv: Driver = _backend(p.scheme).from_url(url, p, **kwargs)
    return drv


def schemes() -> tuple[str, ...]:
    return tuple(_SCHEMES)
