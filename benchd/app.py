"""The FastAPI application: ``create_app`` only builds it (routers, error handlers, static
page, lifespan).  The lifespan opens storage (and recovers after a crash), the event hub,
the solve job pool and the bench (driver + acquisition threads); shutdown reverses that.
"""

from __future__ import annotations

import time
from collections.abc import AsyncIterator, Callable
from contextlib import asynccontextmanager
from pathlib import Path
from typing import Any

from fastapi import FastAPI, Request
from fastapi.exceptions import RequestValidationError
from fastapi.middleware.cors import CORSMiddleware
from fastapi.responses import JSONResponse
from fastapi.staticfiles import StaticFiles
from sqlalchemy.exc import OperationalError

from benchd.api import ROUTERS
from benchd.api.contract import install_openapi, operation_id
from benchd.api.events import QuietDisconnect
from benchd.bench import Bench, BenchBusy, BenchLocked, RecordingError, StorageUnavailable
from benchd.downloads import DownloadSlots
from benchd.events import EventHub
from benchd.guards import BodyLimit, SealCheck, crashpoint, trusted_hosts
from benchd.job_protocol import Jobs
from benchd.jobs import JobManager, JobState
from benchd.memtrim import MemoryTrim
from benchd.metrics import make_registry
from benchd.protocol import NotAllowed
from benchd.samplefile import SampleFileError
from benchd.settings import Settings, load_settings
from benchd.storage import (
    DatabaseGone,
    InvalidInput,
    NotFound,
    StateConflict,
    Storage,
    db_error_kind,
)

WEB_DIR = Path(__file__).resolve().parent.parent / "web"


def _solve_listener(storage: Storage, hub: EventHub) -> Callable[[JobState], None]:
    """Job state -> stored solve row + ``solve`` event (progress is throttled by the pool)."""

    def on_update(st: JobState) -> None:
        sid = int(st.id)
        fields: dict[str, Any] = {"status": st.status, "progress": st.progress,
                                  "message": st.message}
        if st.started is not None:
            fields["started_at"] = st.started
        if st.finished is not None:
            fields["finished_at"] = st.finished
        if st.status == "done":
            fields["result"] = st.result
            crashpoint("solve_result")  # the worker's result is here, not yet stored
        if st.error is not None:
            fields["error"] = st.error
        storage.update_solve(sid, **fields)
        hub.publish("solve", {"id": sid, "status": st.status, "progress": st.progress,
                              "message": st.message, "error": st.error})

    return on_update


def _handlers(app: FastAPI) -> None:
    @app.exception_handler(NotAllowed)
    async def not_allowed(request: Request, exc: NotAllowed) -> JSONResponse:
        return JSONResponse(
            status_code=409,
            content={"detail": str(exc), "state": exc.state,
                     "allowed_actions": list(exc.allowed)},
        )

    @app.exception_handler(BenchBusy)
    async def busy(request: Request, exc: BenchBusy) -> JSONResponse:
        return JSONResponse(status_code=409, content={"detail": str(exc), **exc.info})

    @app.exception_handler(NotFound)
    async def not_found(request: Request, exc: NotFound) -> JSONResponse:
        return JSONResponse(status_code=404, content={"detail": str(exc)})

    @app.exception_handler(InvalidInput)
    async def invalid(request: Request, exc: InvalidInput) -> JSONResponse:
        return JSONResponse(status_code=422, content={"detail": str(exc)})

    @app.exception_handler(RequestValidationError)
    async def unprocessable(request: Request, exc: RequestValidationError) -> JSONResponse:
        # FastAPI's default echoes the input, which fails to serialize for NaN/inf (a 500).
        detail = [{"loc": list(e.get("loc", ())), "msg": e.get("msg", ""),
                   "type": e.get("type", "")} for e in exc.errors()]
        return JSONResponse(status_code=422, content={"detail": detail})

    @app.exception_handler(RecordingError)
    async def no_space(request: Request, exc: RecordingError) -> JSONResponse:
        return JSONResponse(status_code=507, content={"detail": str(exc)})

    @app.exception_handler(OperationalError)
    async def db_down(request: Request, exc: OperationalError) -> JSONResponse:
        # The database is full (507), or locked by another process beyond the busy
        # timeout, or unreachable (503).
        detail = str(exc.orig or exc)[:200]
        if db_error_kind(exc) == "full":
            return JSONResponse(status_code=507, content={
                "detail": f"database full, nothing was changed: {detail}; free disk space"})
        return JSONResponse(status_code=503, headers={"Retry-After": "5"}, content={
            "detail": f"database unavailable, nothing was changed: {detail}"})

    @app.exception_handler(StorageUnavailable)
    async def store_failed(request: Request, exc: StorageUnavailable) -> JSONResponse:
        code = 507 if exc.error_kind == "full" else 503
        return JSONResponse(status_code=code, headers={"Retry-After": "5"},
                            content={"detail": str(exc)})

    @app.exception_handler(DatabaseGone)
    async def db_gone(request: Request, exc: DatabaseGone) -> JSONResponse:
        return JSONResponse(status_code=503, content={"detail": str(exc)})

    @app.exception_handler(BenchLocked)
    async def bench_locked(request: Request, exc: BenchLocked) -> JSONResponse:
        return JSONResponse(status_code=503, headers={"Retry-After": "2"},
                            content={"detail": str(exc)})

    @app.exception_handler(SampleFileError)
    async def sample_file(request: Request, exc: SampleFileError) -> JSONResponse:
        return JSONResponse(status_code=409, content={"detail": f"sample file: {exc}"})

    @app.exception_handler(RecursionError)
    async def too_deep(request: Request, exc: RecursionError) -> JSONResponse:
        return JSONResponse(status_code=422, content={
            "detail": "request body: JSON nested too deeply"})

    @app.exception_handler(StateConflict)
    async def conflict(request: Request, exc: StateConflict) -> JSONResponse:
        return JSONResponse(status_code=409, content={"detail": str(exc)})


def create_app(settings: Settings | None = None) -> FastAPI:
    settings = settings or load_settings()

    @asynccontextmanager
    async def lifespan(app: FastAPI) -> AsyncIterator[None]:
        settings.data_dir.mkdir(parents=True, exist_ok=True)
        storage = Storage(settings.resolved_database_url, data_dir=settings.data_dir,
                          busy_timeout_s=settings.db_busy_timeout_s, bench_id=settings.bench_id)
        app.state.paths_normalized = storage.normalize_sample_paths()
        queue = storage.dialect == "postgresql"  # solves through the lab's queue
        app.state.recovered = storage.recover_after_crash(solve_queue=queue)
        from benchd.campaign_zip import clean_orphan_imports

        app.state.orphans_removed = clean_orphan_imports(storage, settings.data_dir / "samples")
        # Every sealed file against its sha256, in the background (health shows the result).
        app.state.seals = SealCheck(storage)
        app.state.seals.start()
        app.state.downloads = DownloadSlots(settings.max_downloads)
        hub = EventHub(settings.sse_queue)
        jobs: Jobs  # either runner (benchd.job_protocol)
        if queue:
            from benchd.solve_queue import QueueJobs

            jobs = QueueJobs(storage, run_worker=settings.solve_worker == "daemon",
                             lease_s=settings.solve_lease_s,
                             on_change=lambda s: hub.publish("solve", {
                                 k: s[k] for k in ("id", "status", "progress", "message",
                                                   "error")}))
        else:
            jobs = JobManager(settings.solve_workers, on_update=_solve_listener(storage, hub))
        bench = Bench(settings, storage, hub)
        app.state.storage, app.state.hub, app.state.jobs, app.state.bench = (
            storage, hub, jobs, bench)
        app.state.registry = make_registry(bench, hub, jobs, storage)
        app.state.stopping = False
        app.state.started_at = time.time()
        bench.start()
        app.state.memtrim = MemoryTrim(settings.memory_trim_s)
        app.state.memtrim.start()
        try:
            yield
        finally:
            app.state.stopping = True
            app.state.memtrim.stop()
            bench.stop()
            jobs.shutdown()
            storage.close()

    app = FastAPI(
        title="benchd",
        summary="IMU calibration bench daemon: plate-to-plate protocol, storage, solves",
        lifespan=lifespan,
        generate_unique_id_function=operation_id,
    )
    app.state.settings = settings
    app.add_middleware(QuietDisconnect)  # innermost: a gone live-stream client is no error
    app.add_middleware(BodyLimit, default=settings.max_body_bytes,
                       per_path={"/api/campaigns/import": settings.max_import_bytes})
    trusted_hosts(app, settings.allowed_hosts)
    if settings.cors_origins:
        app.add_middleware(
            CORSMiddleware, allow_origins=settings.cors_origins,
            allow_methods=["GET", "POST"], allow_headers=["Authorization", "Content-Type"],
        )
    _handlers(app)
    for r in ROUTERS:
        app.include_router(r)
    install_openapi(app)
    if (WEB_DIR / "index.html").is_file():
        # Mounted last so every /api route wins; html=True serves index.html at "/".
        app.mount("/", StaticFiles(directory=WEB_DIR, html=True), name="web")
    return app
