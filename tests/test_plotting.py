"""Figures drawn side by side in forked processes (sloshgen.plotting.draw_all): the same bytes as
drawn one after the other, a child's failure raised as itself, nothing left running."""

import os

import numpy as np
import pytest

from sloshgen.plotting import draw_all, pyplot, save


def _jobs(out, fail_at=None):
    def job(k):
        def draw():
            if k == fail_at:
                raise ValueError(f"figure {k} cannot be drawn")
            plt = pyplot()
            fig, ax = plt.subplots(2, 1, figsize=(4, 3))
            t = np.linspace(0, 1, 500)
            ax[0].plot(t, np.sin((k + 1) * 7 * t), label=f"mode {k}")
            ax[1].semilogy(t, 1e-12 + t ** (k + 1))
            ax[0].legend()
            save(fig, out / f"f{k}.png", dpi=60)
        return draw
    return [job(k) for k in range(5)]


def test_side_by_side_writes_the_bytes_of_one_after_the_other(tmp_path):
    (tmp_path / "seq").mkdir()
    (tmp_path / "par").mkdir()
    draw_all(_jobs(tmp_path / "seq"), workers=1)
    draw_all(_jobs(tmp_path / "par"), workers=3)
    names = sorted(p.name for p in (tmp_path / "seq").iterdir())
    assert names == [f"f{k}.png" for k in range(5)]
    assert names == sorted(p.name for p in (tmp_path / "par").iterdir())
    for n in names:
        assert (tmp_path / "seq" / n).read_bytes() == (tmp_path / "par" / n).read_bytes(), n


def _children() -> set[int]:
    """This process's children, zombies included (a child not reaped is still listed)."""
    me, out = os.getpid(), set()
    for d in os.listdir("/proc"):
        if d.isdigit():
            try:
                with open(f"/proc/{d}/stat") as fh:
                    if int(fh.read().rsplit(")", 1)[1].split()[1]) == me:
                        out.add(int(d))
            except (OSError, ValueError, IndexError):
                pass
    return out


@pytest.mark.parametrize("fail_at", [0, 1])  # in this process, in a child
def test_a_failing_figure_is_raised_as_itself_and_no_child_is_left(tmp_path, fail_at):
    before = _children()
    with pytest.raises(ValueError, match=f"figure {fail_at} cannot be drawn"):
        draw_all(_jobs(tmp_path, fail_at=fail_at), workers=2)
    assert _children() == before  # every child killed or finished, and reaped
