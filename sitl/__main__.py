"""``python -m sitl``: run a simulated fleet."""

import sys

from sitl.cli import main

sys.exit(main())
