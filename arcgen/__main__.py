"""`python -m arcgen ...`: the command line, the same as `arcgen ...`."""

import sys

from arcgen.cli import main

sys.exit(main())
