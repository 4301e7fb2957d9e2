"""``python -m comocavs_sumo.cli``: the ``comocavs`` command."""

import sys

from comocavs_sumo.cli.main import main

sys.exit(main())
