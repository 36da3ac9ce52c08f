"""`benchd` command line: one dispatcher, each subcommand in the module that owns it.

Subcommand modules are imported lazily so that, e.g., `benchd solve` never imports the web
stack.  A module registers itself with ``add_arguments(parser)`` and ``run(args) -> int``.
"""

from __future__ import annotations

import argparse
import importlib
import sys

# name -> (module, one-line help)
COMMANDS: dict[str, tuple[str, str]] = {
    "simulate": ("solver.cli.simulate", "simulate a calibration campaign directory"),
    "solve": ("solver.cli.solve", "solve a campaign directory, write a result file"),
    "plan": ("solver.cli.plan", "list, show, check, predict and design calibration plans"),
    "noise": ("solver.cli.noise", "Allan deviation and noise terms of a static record"),
    "export": ("solver.cli.export", "a result's compensation for navigation software"),
    "apply": ("solver.cli.apply", "apply a calibration to raw samples"),
    "compare": ("solver.cli.compare", "each parameter's change between two results"),
    "decode": ("drivers.cli_decode", "decode a raw capture to JSON lines"),
    "capture": ("drivers.cli_capture", "record raw bytes or CAN frames from a device"),
    "token": ("benchd.token_cli", "add, list and revoke people's API tokens (roles)"),
    "serve": ("benchd.serve", "run the bench daemon (simulated IMU by default)"),
    "run-demo": ("benchd.demo", "what `make run` starts"),
    "worker": ("benchd.worker_cli", "run the lab's solves from the PostgreSQL queue"),
    "db": ("benchd.db_cli", "database schema: `benchd db upgrade`, `benchd db current`"),
}


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    parser = argparse.ArgumentParser(prog="benchd", description="IMU calibration bench")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    sub.required = True
    if argv and argv[0] in COMMANDS:
        # Only the chosen subcommand's module is imported.
        name = argv[0]
        modname, help_ = COMMANDS[name]
        mod = importlib.import_module(modname)
        p = sub.add_parser(name, help=help_, description=help_)
        mod.add_arguments(p)
        args = parser.parse_args(argv)
        return int(mod.run(args) or 0)
    for name, (_, help_) in COMMANDS.items():
        sub.add_parser(name, help=help_)
    parser.parse_args(argv)
    return 2


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
