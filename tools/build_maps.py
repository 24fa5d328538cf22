#!/usr/bin/env python3
"""Generate the shipped Lanelet2 maps (``hplan maps build`` runs the same code).

Writes ``test_track.osm``, ``urban.osm`` and ``maps.yaml`` into
``planning_common/maps/data`` (or ``--output``) and prints what it wrote.
Regenerate and commit them whenever ``planning_common/maps/builder.py`` changes;
the unit tests check that the committed files match a fresh build.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

# Run from a checkout without installing the project first.
sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from planning_common.maps import HDMap  # noqa: E402
from planning_common.maps.builder import build_all  # noqa: E402
from planning_common.maps.hdmap import shipped_maps_dir  # noqa: E402


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--output", type=Path, default=shipped_maps_dir(),
                        help="folder to write into (default: %(default)s)")
    args = parser.parse_args(argv)
    for path in build_all(args.output):
        if path.suffix == ".osm":
            hdmap = HDMap.load(path)
            print(f"{path}: {len(hdmap.lanelet_ids())} lanelets, "
                  f"{len(hdmap.regulatory_elements())} regulatory elements")
        else:
            print(path)
    return 0


if __name__ == "__main__":
    sys.exit(main())
