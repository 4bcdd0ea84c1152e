"""Figures drawn side by side in forked processes (sloshgen.plotting.draw_all): the same bytes as
drawn one after the other, a child's failure raised as itself, nothing left running."""

import os

import numpy as np
import pytest

from sloshgen.plotting import draw_all, pyplot, save


def _draw(out, k, fail=False, sleep=0.0):
    """One figure job (module level, so a painter can take it pickled)."""
    import time

    if fail:
        raise ValueError(f"figure {k} cannot be drawn")
    time.sleep(sleep)
    plt = pyplot()
    fig, ax = plt.subplots(2, 1, figsize=(4, 3))
    t = np.linspace(0, 1, 500)
    ax[0].plot(t, np.sin((k + 1) * 7 * t), label=f"mode {k}")
    ax[1].semilogy(t, 1e-12 + t ** (k + 1))
    ax[0].legend()
    save(fig, out / f"f{k}.png", dpi=60)


def _jobs(out, fail_at=None):
    """Five figure jobs as closures (which cannot be pickled)."""
    def job(k):
        return lambda: _draw(out, k, fail=k == fail_at)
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


def _painter_jobs(out, **kw):
    import functools

    return [functools.partial(_draw, out, k, **(kw if k == 2 else {})) for k in range(4)]


def test_the_painter_draws_the_bytes_of_this_process(tmp_path):
    """start_painter's process, forked before matplotlib was needed, draws the jobs it is sent:
    the same files as drawn here one after the other, and nothing left running after it."""
    from sloshgen import plotting

    before = _children()
    (tmp_path / "here").mkdir()
    (tmp_path / "painter").mkdir()
    painter = plotting._Painter(preload=())
    try:
        assert painter.draw(_painter_jobs(tmp_path / "painter"))
        assert painter.draw(_painter_jobs(tmp_path / "painter"))  # it serves more than one draw_all
    finally:
        painter.close()
    draw_all(_painter_jobs(tmp_path / "here"), workers=1)
    names = sorted(p.name for p in (tmp_path / "here").iterdir())
    assert names == [f"f{k}.png" for k in range(4)]
    for n in names:
        assert (tmp_path / "here" / n).read_bytes() == (tmp_path / "painter" / n).read_bytes(), n
    assert _children() == before


def test_a_painter_that_fails_or_cannot_take_the_jobs_leaves_them_to_this_process(tmp_path):
    from sloshgen import plotting

    before = _children()
    painter = plotting._Painter(preload=())
    try:
        assert not painter.draw(_jobs(tmp_path))  # closures cannot be pickled: drawn here instead
        assert painter.pid is not None  # and the painter is still there for the next
        assert not painter.draw(_painter_jobs(tmp_path, fail=True))  # a figure failed there
        assert painter.pid is None  # stopped: the caller draws, and raises the figure's error
    finally:
        painter.close()
    assert _children() == before


def test_an_interruption_while_the_painter_draws_stops_it_and_its_children(tmp_path):
    """A signal while the painter draws (here SIGALRM raising KeyboardInterrupt, as Ctrl-C does):
    the painter's process group is killed and gone before the interruption goes on, so no figure
    is written after it."""
    import signal
    import time

    from sloshgen import plotting

    before = _children()
    painter = plotting._Painter(preload=())
    pgid = painter.pid

    def interrupt(signum, frame):
        raise KeyboardInterrupt

    old = signal.signal(signal.SIGALRM, interrupt)
    signal.setitimer(signal.ITIMER_REAL, 1.5)
    try:
        with pytest.raises(KeyboardInterrupt):
            painter.draw(_painter_jobs(tmp_path, sleep=3.0))
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
        signal.signal(signal.SIGALRM, old)
    assert painter.pid is None and not plotting._group_alive(pgid)
    assert _children() == before
    written = sorted(p.name for p in tmp_path.iterdir())
    time.sleep(2.0)  # the sleeping figure (f2) would have been written by now
    assert sorted(p.name for p in tmp_path.iterdir()) == written and "f2.png" not in written
