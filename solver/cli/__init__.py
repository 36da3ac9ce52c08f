"""The solver's commands (`benchd simulate`, `benchd solve`, ...), one module each.

Each module has ``add_arguments(parser)`` and ``run(args) -> int``, dispatched lazily by
:mod:`benchd.cli`.
"""
