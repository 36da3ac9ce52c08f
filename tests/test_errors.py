"""Every error the daemon raises on purpose derives from benchd.errors.BenchdError (issue 26),
and keeps its standard base where callers catch it by that (LookupError, ValueError...)."""

from __future__ import annotations

import importlib
import inspect
import pkgutil

import benchd
from benchd.errors import BenchdError

# The bench's own errors move to benchd/bench/errors.py with the bench's split (issue 26
# item 1); they join the root there.


def _daemon_exceptions() -> dict[str, type[BaseException]]:
    out = {}
    for m in pkgutil.walk_packages(benchd.__path__, "benchd."):
        if m.name.startswith("benchd.migrations"):  # Alembic scripts, run by Alembic only
            continue
        mod = importlib.import_module(m.name)
        for name, obj in vars(mod).items():
            if (inspect.isclass(obj) and issubclass(obj, BaseException)
                    and obj.__module__ == mod.__name__):
                out[f"{mod.__name__}.{name}"] = obj
    return out


def test_every_daemon_error_has_the_benchd_root() -> None:
    found = _daemon_exceptions()
    assert len(found) >= 15, sorted(found)
    stray = sorted(k for k, cls in found.items() if not issubclass(cls, BenchdError))
    assert stray == [], stray


def test_the_standard_bases_are_kept() -> None:
    from benchd.errors import JobExists, JobFinished, UnknownJob
    from benchd.samplefile import SampleFileError
    from benchd.storage import InvalidInput, NotFound

    assert issubclass(NotFound, LookupError) and issubclass(InvalidInput, ValueError)
    assert issubclass(UnknownJob, KeyError) and issubclass(JobFinished, ValueError)
    assert issubclass(JobExists, ValueError) and issubclass(SampleFileError, ValueError)
