"""Files the daemon tests check or hand to the daemon."""

from __future__ import annotations

import hashlib
from pathlib import Path


def sha256(path: str) -> str:
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()
