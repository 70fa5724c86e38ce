"""Regenerates forearm_sim/data/tendon_curve.npy, the nodes of the integrated Rack & Ross
tendon curve, from :func:`forearm_sim.muscle.reconstruction.tendon_curve_table`.

    python scripts/generate_tendon_curve.py

The laws in ``forearm_sim/muscle/curves.py`` read the stored nodes (they depend on no
layer above them); the tests check the file against a fresh computation.
"""

from __future__ import annotations

import numpy as np

from forearm_sim.muscle import curves, reconstruction


def main() -> int:
    np.save(curves.TENDON_CURVE_FILE, reconstruction.tendon_curve_table())
    print(f"wrote {curves.TENDON_CURVE_FILE}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
