import signal
import sys

# Ctrl-C while the package loads is held until it has loaded (cpmlang.cli.deferred_interrupt
# says why), then ends the command quietly with the usual status.
_pressed: list[int] = []
signal.signal(signal.SIGINT, lambda signum, frame: _pressed.append(signum))
from cpmlang.cli import exit_process, main  # noqa: E402 - after the handler on purpose

signal.signal(signal.SIGINT, signal.default_int_handler)
if _pressed:
    print("interrupted", file=sys.stderr)
    exit_process(130)
exit_process(main())
