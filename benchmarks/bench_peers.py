"""sloshgen's compiled kernels against Pinocchio, MuJoCo and PyDy: ``sloshgen bench`` as a script.

    python benchmarks/bench_peers.py [--pendulums 1,2,3,5,10,20] [--repeats 5] [--out docs/benchmarks]

The benchmark itself ships with the package (``sloshgen.bench.timing``), so ``sloshgen bench``
works from an installed wheel; this script is the same entry point from a checkout.
"""

import sys

from sloshgen.bench.timing import main

if __name__ == "__main__":
    sys.exit(main())
