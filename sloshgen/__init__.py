"""sloshgen: the Kibzun & Miroshkin (2009) spacecraft-with-slosh model, derived, verified, generated."""

import os

__version__ = "0.1.0"

# One thread for OpenBLAS (CasADi's, under IPOPT's MUMPS, and numpy's), unless the user set it: its
# threads gained nothing on our problems' small dense blocks (the three-tank stage's robust slew
# 81.9 s alone either way, 165 % against 103 % of a core) and cost a fifth where two solves share
# the two cores (a test run's two workers: 89.5 s and 102.8 s against 69.8 s and 84.7 s). OpenBLAS
# reads it when it is loaded: CasADi's with its IPOPT plugin at the first solve, numpy's when numpy
# is first imported.
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
