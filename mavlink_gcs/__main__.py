"""``python -m mavlink_gcs ...``: the ``mavgcs`` CLI (``mavlink_gcs.cli:main``)."""

import sys

from mavlink_gcs.cli import main

sys.exit(main())
