"""`benchd serve`: run the daemon.  With no options: a simulated bench (the simulated serial
IMU behind a pty, through the real serial driver) and SQLite under ./var, on 127.0.0.1.

Prints the page URL with the token, the way Jupyter does; the token is never logged
otherwise (uvicorn's access log shows paths without the query of the page URL only once).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--config", type=Path, help="TOML settings file (keys as in Settings)")
    p.add_argument("--device", dest="device_url",
                   help="driver URL, e.g. serial:///dev/ttyUSB0?format=kvh1750&baud=921600 "
                        "(default: the simulated pty IMU)")
    p.add_argument("--sim-speed", dest="sim_speed", type=float,
                   help="accelerate the simulated bench's clock by this factor")
    p.add_argument("--sim-rate", dest="sim_rate_hz", type=float,
                   help="sample rate of the simulated IMU [Hz]")
    p.add_argument("--host", help="bind address (default 127.0.0.1)")
    p.add_argument("--port", type=int, help="port (default 8765; 0 = any free port)")
    p.add_argument("--data-dir", dest="data_dir", type=Path, help="data directory (./var)")
    p.add_argument("--database-url", dest="database_url",
                   help="SQLAlchemy URL (default sqlite under the data directory)")
    p.add_argument("--token", help="bearer token (default: random, printed)")


def run(args: argparse.Namespace) -> int:
    import uvicorn

    from benchd.app import create_app
    from benchd.settings import load_settings

    try:
        settings = load_settings(
            args.config,
            device_url=args.device_url, sim_speed=args.sim_speed, sim_rate_hz=args.sim_rate_hz,
            host=args.host, port=args.port, data_dir=args.data_dir,
            database_url=args.database_url, token=args.token,
        )
    except ValueError as err:
        print(f"benchd serve: {err}", file=sys.stderr)
        return 2
    # The schema first: a database behind the migrations is refused here with the command
    # that upgrades it, not as a traceback from the server's start-up.
    from benchd.dbmigrate import SchemaError
    from benchd.storage import Storage

    settings.data_dir.mkdir(parents=True, exist_ok=True)
    try:
        Storage(settings.resolved_database_url, data_dir=settings.data_dir,
                busy_timeout_s=settings.db_busy_timeout_s, bench_id=settings.bench_id).close()
    except SchemaError as err:
        print(f"benchd serve: {err}", file=sys.stderr)
        return 1
    app = create_app(settings)
    config = uvicorn.Config(app, host=settings.host, port=settings.port, log_level="warning",
                            access_log=False)
    server = uvicorn.Server(config)

    # Print the URL once the socket is bound (port 0 picks a free one).
    orig_startup = server.startup

    async def startup(sockets: list | None = None) -> None:
        await orig_startup(sockets)
        port = settings.port
        for s in server.servers:
            for sock in s.sockets:
                port = sock.getsockname()[1]
        host = "127.0.0.1" if settings.host in ("0.0.0.0", "") else settings.host
        print(
            f"benchd serving {settings.resolved_device_url} "
            f"(database {settings.resolved_database_url.split(':', 1)[0]})\n"
            f"    open the bench page:\n    http://{host}:{port}/?token={settings.token}",
            flush=True,
        )

    server.startup = startup  # type: ignore[method-assign]
    server.run()
    return 0
