"""The ``cpmlang`` command: one entry point, one module per group of subcommands.

Each module in :data:`COMMAND_MODULES` defines ``register(subparsers)``, which adds its
subcommands and sets ``func`` on each. Modules import their heavy dependencies (torch, pybullet)
inside the command functions, so ``cpmlang check`` never loads a simulator or a network.
"""

from __future__ import annotations

import contextlib
import importlib
import os
import signal
import sys
import threading
from typing import NoReturn

from cpmlang.cli.arguments import CpmArgumentParser
from cpmlang.errors import CpmError

# Order is the order of `cpmlang --help`.
COMMAND_MODULES = [
    "cpmlang.cli.lang_commands",  # check, fmt, primitives
    "cpmlang.cli.world_commands",  # objects, tasks, scene, eval
    "cpmlang.cli.data_commands",  # data generate|stats|show|examples
    "cpmlang.cli.train_commands",  # train primitive
    "cpmlang.cli.run_commands",  # run, demo
    "cpmlang.cli.robot_commands",  # execute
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


class Terminated(BaseException):
    """SIGTERM arrived: unwinds like Ctrl-C, so files being written are left whole (or not at all)."""


def _install_sigterm_handler() -> None:
    """SIGTERM raises :class:`Terminated` in this process; a worker forked from it (which inherits
    the handler) dies of the signal as it would have without it, quietly."""
    main_pid = os.getpid()

    def on_sigterm(signum, frame):
        if os.getpid() != main_pid:
            signal.signal(signal.SIGTERM, signal.SIG_DFL)
            os.kill(os.getpid(), signal.SIGTERM)
            return
        raise Terminated

    signal.signal(signal.SIGTERM, on_sigterm)


@contextlib.contextmanager
def deferred_interrupt():
    """Hold Ctrl-C while modules load, and say afterwards whether it came (the yielded list is
    non-empty). A KeyboardInterrupt raised inside a third-party import can surface as another
    error with a traceback (numpy's ImportError, lark's RuntimeError), so none is raised there.
    Off the main thread (where signals cannot be handled) it holds nothing."""
    pressed: list[int] = []
    if threading.current_thread() is not threading.main_thread():
        yield pressed
        return
    previous = signal.signal(signal.SIGINT, lambda signum, frame: pressed.append(signum))
    try:
        yield pressed
    finally:
        signal.signal(signal.SIGINT, previous)


def main(argv: list[str] | None = None) -> int:
    """Run the command line; return the exit status (0 ok, 1 user error, 2 usage error, 130 interrupted,
    143 terminated, 141 closed pipe)."""
    with deferred_interrupt() as pressed:
        parser = build_parser()
        args = parser.parse_args(argv)
    if pressed:  # Ctrl-C while the command modules loaded: as quiet as during the work
        print("interrupted", file=sys.stderr)
        return 130
    if not getattr(args, "func", None):
        parser.print_help()
        return 0
    previous_handler = signal.getsignal(signal.SIGTERM)
    _install_sigterm_handler()
    try:
        status = args.func(args)
        sys.stdout.flush()  # a closed pipe shows here, inside the handler below
    except CpmError as error:
        print(error.render(), file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        signal.signal(signal.SIGINT, signal.SIG_IGN)  # a second Ctrl-C while exiting must not kill the process mid-cleanup
        print("interrupted", file=sys.stderr)
        return 130
    except Terminated:
        print("terminated", file=sys.stderr)
        return 143
    except BrokenPipeError:
        return _quiet_broken_pipe()
    except OSError as error:
        if error.filename is None:  # not about a path the user gave: a real fault, keep its traceback
            raise
        where = error.filename if error.filename2 is None else f"{error.filename} -> {error.filename2}"
        print(f"{where}: {error.strerror or error}", file=sys.stderr)
        return 1
    finally:
        signal.signal(signal.SIGTERM, previous_handler)  # main() called from Python leaves it as it was
    return int(status or 0)


def _quiet_broken_pipe() -> int:
    """``cpmlang check --json ... | head``: the reader left; stop quietly, as other tools do.
    stdout points at /dev/null afterwards so the interpreter's final flush does not fail again."""
    os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
    return 141  # 128 + SIGPIPE, what a shell reports for a tool killed by the closed pipe


def exit_process(status: int) -> NoReturn:
    """End the process with ``status``, as the ``cpmlang`` script and ``python -m cpmlang`` do.

    After Ctrl-C (status 130) the interpreter's own shutdown cannot be trusted with the status:
    when the KeyboardInterrupt had come up through ``exec`` of a string (scipy runs one while it
    imports, and the work imports scipy lazily), ``Py_RunMain`` killed the process with SIGINT
    at exit (seen in gdb; CPython's "unhandled KeyboardInterrupt" flag, by all signs), so a
    clean 130 became death by SIGINT (-2): 7 of 30 times with the ``signals/run-sigint`` probe's
    Ctrl-C sent 0.35-0.6 s after the start (CPython 3.11), 0 of 30 with this exit. And a
    half-imported extension can abort while it is torn down. So the atexit handlers
    (multiprocessing's pool clean-up among them) run and the streams are flushed here, and the
    process then exits at once. Files being written are already whole or absent: the unwinding
    that led here closed them."""
    if status != 130:
        sys.exit(status)
    import atexit

    atexit._run_exitfuncs()
    for stream in (sys.stdout, sys.stderr):
        with contextlib.suppress(Exception):
            stream.flush()
    os._exit(status)


def console() -> NoReturn:
    """The ``cpmlang`` script's entry point: :func:`main`, then :func:`exit_process`."""
    exit_process(main())


if __name__ == "__main__":  # pragma: no cover
    console()
