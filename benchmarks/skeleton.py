"""The bare skeleton of swarmrt's lockstep message pattern, by hand (``swarmrt bench`` runs it
beside ``swarmrt up`` as its ``skeleton`` part): ``python benchmarks/skeleton.py --robots 4,16``.
The code is :mod:`swarmrt.bench.skeleton`."""

import sys

from swarmrt.bench.skeleton import main

if __name__ == "__main__":
    sys.exit(main())
