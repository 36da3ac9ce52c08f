"""Typed readers of JSON fields, shared by the solver's file readers (campaign, plan, result).

Each reader checks one field of a parsed JSON document and returns it typed, or raises an
error naming the field (``where.key``) and what is allowed.  The error class defaults to
:class:`CampaignError`; a reader of another contract passes its own (``error=PlanError``),
so the messages of every format stay as they are.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from pathlib import PurePosixPath
from typing import Any


class CampaignError(ValueError):
    """Bad campaign or result input; the message names the file and the line or field."""


Error = type[ValueError]


def is_number(v: Any) -> bool:
    """A JSON number (bool is not one, though Python counts it as an int)."""
    return isinstance(v, (int, float)) and not isinstance(v, bool)


def number(obj: Mapping[str, Any], key: str, where: str, *, positive: bool = False,
           nonnegative: bool = False, error: Error = CampaignError) -> float:
    """A required finite number, optionally > 0 or >= 0."""
    if key not in obj:
        raise error(f"{where}.{key}: missing (expected a number)")
    v = obj[key]
    if not is_number(v):
        raise error(f"{where}.{key}: expected a number, got {v!r}")
    v = float(v)
    if not math.isfinite(v):
        raise error(f"{where}.{key}: must be finite, got {v!r}")
    if positive and v <= 0.0:
        raise error(f"{where}.{key}: must be > 0, got {v!r}")
    if nonnegative and v < 0.0:
        raise error(f"{where}.{key}: must be >= 0, got {v!r}")
    return v


def optional_number(obj: Mapping[str, Any], key: str, where: str, *, positive: bool = False,
                    nonnegative: bool = False, error: Error = CampaignError) -> float | None:
    """:func:`number`, or None when the field is absent or null."""
    if obj.get(key) is None:
        return None
    return number(obj, key, where, positive=positive, nonnegative=nonnegative, error=error)


def finite_number(v: Any, where: str, *, error: Error = CampaignError) -> float:
    """A value that must be a finite number (the field is known to be there)."""
    if not is_number(v) or not math.isfinite(float(v)):
        raise error(f"{where}: expected a finite number, got {v!r}")
    return float(v)


def number_or_nan(v: Any, where: str, *, error: Error = CampaignError) -> float:
    """A number written by a writer that stores a non-finite value as null (-> NaN)."""
    if v is None:
        return math.nan
    if not is_number(v):
        raise error(f"{where}: expected a number, got {v!r}")
    return float(v)


def string(obj: Mapping[str, Any], key: str, where: str, *,
           error: Error = CampaignError) -> str:
    """A required string."""
    if key not in obj:
        raise error(f"{where}.{key}: missing (expected a string)")
    v = obj[key]
    if not isinstance(v, str):
        raise error(f"{where}.{key}: expected a string, got {v!r}")
    return v


def json_object(obj: Mapping[str, Any], key: str, where: str, *,
                error: Error = CampaignError) -> Mapping[str, Any]:
    """A required JSON object."""
    if key not in obj:
        raise error(f"{where}.{key}: missing (expected an object)")
    v = obj[key]
    if not isinstance(v, Mapping):
        raise error(f"{where}.{key}: expected an object, got {type(v).__name__}")
    return v


def optional_numbers(obj: Mapping[str, Any], key: str, where: str, n: int, *,
                     nonnegative: bool = False,
                     error: Error = CampaignError) -> tuple[float, ...] | None:
    """An optional list of ``n`` finite numbers; None when absent or null."""
    if key not in obj or obj[key] is None:
        return None
    v = obj[key]
    if (not isinstance(v, list) or len(v) != n or not all(is_number(x) for x in v)
            or not all(math.isfinite(x) for x in v)):
        raise error(f"{where}.{key}: expected a list of {n} finite numbers, got {v!r}")
    if nonnegative and any(x < 0 for x in v):
        raise error(f"{where}.{key}: values must be >= 0, got {v!r}")
    return tuple(float(x) for x in v)


def relative_file_name(name: Any, where: str, *, error: Error = CampaignError) -> str:
    """A file name that must be a plain relative path inside a directory (forward slashes,
    no absolute path, no ``..``); returned normalized."""
    if not isinstance(name, str) or not name.strip():
        raise error(f"{where}: expected a non-empty relative file name, got {name!r}")
    if "\\" in name or name.startswith("/") or (len(name) > 1 and name[1] == ":"):
        raise error(
            f"{where}: {name!r} must be a relative path inside the campaign directory "
            "(forward slashes, no absolute paths)"
        )
    p = PurePosixPath(name)
    if any(part == ".." for part in p.parts):
        raise error(f"{where}: {name!r} must not contain '..' (files stay inside the "
                    "campaign directory)")
    if p.name in ("", ".") or name.endswith("/"):
        raise error(f"{where}: {name!r} is not a file name")
    return str(p)


def is_hex64(v: Any) -> bool:
    """A sha256 digest as written: 64 lowercase hex digits."""
    return isinstance(v, str) and len(v) == 64 and all(c in "0123456789abcdef" for c in v)
