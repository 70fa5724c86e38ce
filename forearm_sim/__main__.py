"""``python -m forearm_sim`` runs the ``forearm-sim`` command."""

import sys

from forearm_sim.cli import main

if __name__ == "__main__":
    sys.exit(main())
