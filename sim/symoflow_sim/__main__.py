"""`python -m symoflow_sim`: see `sidecar.py`."""

import sys

from .sidecar import main

sys.exit(main())
