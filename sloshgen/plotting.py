"""The one plotting mechanism of sloshgen: matplotlib's Agg backend chosen once, figures written one
way. Every plot (simulation, linearisation, optimal control, Monte Carlo, the benchmarks) takes
pyplot from :func:`pyplot` and writes through :func:`save`; matplotlib is imported only when a plot
is made, so a ``--no-plots`` command never loads it (0.3 s).
"""

from __future__ import annotations

import functools
from pathlib import Path

#: PNG's zlib level: PIL's default (6) spent 0.2 s of the built-in burn's 1.05 s of plots for
#: files a third smaller; level 1 keeps them a few hundred kB
PNG_COMPRESS_LEVEL = 1


@functools.cache
def pyplot():
    """``matplotlib.pyplot`` on the non-interactive Agg backend (no display needed), set once per
    process."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def save(fig, path: str | Path, dpi: int = 110) -> str:
    """``fig`` as a PNG at ``path``, then closed; the file's name."""
    fig.savefig(path, dpi=dpi, pil_kwargs={"compress_level": PNG_COMPRESS_LEVEL})
    pyplot().close(fig)
    return Path(path).name
