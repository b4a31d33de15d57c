"""`python -m etts.cli`: the `etts` command line."""

import sys

from etts.cli import main

sys.exit(main())
