"""Regenerates models/thumb_ip.xml and models/wrist.xml from the centroid files.

    python scripts/generate_models.py [--fpl FILE] [--ecrb FILE] [--out DIR]

Defaults: the shipped (synthetic) example centroid files and the repo's models/ folder.
Give a subject's files to build that subject's tendon paths; the capstans keep the
thesis's moment arms. The tests check that the shipped models equal a fresh generation.
"""

from __future__ import annotations

import argparse
import sys
from importlib import resources
from pathlib import Path

from forearm_sim import modelgen
from forearm_sim.centroids import read_centroids
from forearm_sim.errors import InputFileError


def main(argv=None) -> int:
    data = resources.files("forearm_sim.data")
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--fpl", default=str(data / "fpl_centroids.csv"))
    parser.add_argument("--ecrb", default=str(data / "ecrb_centroids.csv"))
    parser.add_argument("--out", default=str(Path(__file__).resolve().parents[1] / "models"))
    args = parser.parse_args(argv)
    try:
        fpl, ecrb = read_centroids(args.fpl), read_centroids(args.ecrb)
    except InputFileError as exc:
        print(f"generate_models: {exc}", file=sys.stderr)
        return 2
    out = Path(args.out)
    (out / "thumb_ip.xml").write_text(modelgen.thumb_xml(fpl, Path(args.fpl).name))
    (out / "wrist.xml").write_text(modelgen.wrist_xml(ecrb, Path(args.ecrb).name))
    print(f"wrote {out / 'thumb_ip.xml'} and {out / 'wrist.xml'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
