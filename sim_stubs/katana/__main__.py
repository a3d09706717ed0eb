"""`python -m sim_stubs.katana --pty | --tcp PORT [fault flags]` (see cli.py)."""

import sys

from .cli import main

sys.exit(main())
