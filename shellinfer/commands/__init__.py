"""CLI sub-commands. Each module defines ``register(subparsers)``, which adds its parser
and sets ``func`` to a ``run(args) -> int``. Modules import their heavy dependencies
inside ``run`` so that ``shellinfer --help`` stays fast."""

COMMANDS = ("simulate", "observe", "measure", "infer", "analyse", "tables")
