import sys

try:
    from cpmlang.cli import main
except KeyboardInterrupt:  # Ctrl-C while the package loads: no traceback, the usual status
    print("interrupted", file=sys.stderr)
    sys.exit(130)

sys.exit(main())
