"""``python -m sim_vehicle``: same as the ``sim-vehicle`` console script."""

import sys

from sim_vehicle.cli import main

sys.exit(main())
