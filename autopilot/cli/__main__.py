"""python -m autopilot.cli: the same as python -m autopilot."""

import sys

from autopilot.cli.main import main

sys.exit(main())
