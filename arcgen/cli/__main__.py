"""`python -m arcgen.cli`: the `arcgen` command."""

import sys

from arcgen.cli import main

sys.exit(main())
