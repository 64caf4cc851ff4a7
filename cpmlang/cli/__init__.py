"""The ``cpmlang`` command: one entry point, one module per group of subcommands.

Each module in :data:`COMMAND_MODULES` defines ``register(subparsers)``, which adds its
subcommands and sets ``func`` on each. Modules import their heavy dependencies (torch, pybullet)
inside the command functions, so ``cpmlang check`` never loads a simulator or a network.
"""

from __future__ import annotations

import importlib
import os
import sys

from cpmlang.cli.arguments import CpmArgumentParser
from cpmlang.errors import CpmError

# Order is the order of `cpmlang --help`.
COMMAND_MODULES = [
    "cpmlang.cli.lang_commands",  # check, fmt, primitives
    "cpmlang.cli.world_commands",  # objects, scene, eval
    "cpmlang.cli.data_commands",  # data generate|stats|show|examples
    "cpmlang.cli.train_commands",  # train primitive
    "cpmlang.cli.run_commands",  # run, demo
    "cpmlang.cli.perception_commands",  # segment
    "cpmlang.cli.bench_commands",  # bench
]


def build_parser() -> CpmArgumentParser:
    """Build the full argument parser from every command module that is present."""
    from cpmlang import __version__

    parser = CpmArgumentParser(
        prog="cpmlang",
        description="Composable part-based manipulation: write skills as part constraints, "
        "run them by composing primitive diffusion models. File formats: docs/formats.md.",
    )
    parser.add_argument("--version", action="version", version=f"cpmlang {__version__}")
    subparsers = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name in COMMAND_MODULES:
        try:
            module = importlib.import_module(name)
        except ModuleNotFoundError as error:
            if error.name == name:  # that group is not built yet
                continue
            raise
        module.register(subparsers)
    return parser


def main(argv: list[str] | None = None) -> int:
    """Run the command line; return the exit status (0 ok, 1 user error, 2 usage error, 130 interrupted)."""
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help()
        return 0
    try:
        status = args.func(args)
        sys.stdout.flush()  # a closed pipe shows here, inside the handler below
    except CpmError as error:
        print(error.render(), file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:
        # `cpmlang check --json ... | head`: the reader left; stop quietly, as other tools do.
        # Point stdout at /dev/null so the interpreter's final flush does not fail again.
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 141  # 128 + SIGPIPE, what a shell reports for a tool killed by the closed pipe
    return int(status or 0)


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
