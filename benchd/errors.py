"""The root of the daemon's own errors.

Every error the daemon raises on purpose derives from :class:`BenchdError`, so a caller
(the API's exception handlers, a CLI, a script) can tell "benchd refused or could not do
this, and says why" from a bug.  The subclasses keep their standard bases too
(``LookupError``, ``ValueError``...) so existing ``except`` clauses still match.

The families: storage (:mod:`benchd.stores.errors`), the schema check
(:mod:`benchd.dbmigrate`), the protocol's refusal (:class:`benchd.protocol.NotAllowed`), the
bench (:mod:`benchd.bench`), jobs (:class:`JobError`), request guards
(:class:`benchd.guards.BodyTooLarge`), sample files and campaign zips.
"""

from __future__ import annotations


class BenchdError(Exception):
    """Base of every error the daemon raises on purpose."""


class JobError(BenchdError):
    """A job runner refused a request (a job id that exists, a runner shut down...)."""


class UnknownJob(JobError, KeyError):
    """No job of that id."""


class JobFinished(JobError, ValueError):
    """The job has already finished: it cannot be cancelled."""


class JobExists(JobError, ValueError):
    """A job of that id was already submitted."""


class JobsShutDown(JobError, RuntimeError):
    """The job runner is shut down: it takes no new job."""
