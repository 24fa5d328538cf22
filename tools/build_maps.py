#!/usr/bin/env python3
"""Generate the shipped Lanelet2 maps: the same job as ``hplan maps build``.

Writes ``test_track.osm``, ``urban.osm`` and ``maps.yaml`` into
``planning_common/maps/data`` (or ``--output DIR``) and prints what it wrote.
Regenerate and commit them whenever ``planning_common/maps/builder.py`` changes;
the unit tests check that the committed files match a fresh build.
"""

from __future__ import annotations

import sys
from pathlib import Path

# Run from a checkout without installing the project first.
sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from hplan_cli.main import main  # noqa: E402

if __name__ == "__main__":
    sys.exit(main(["maps", "build", *sys.argv[1:]]))
