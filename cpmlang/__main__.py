import sys

from cpmlang.cli import main

sys.exit(main())
