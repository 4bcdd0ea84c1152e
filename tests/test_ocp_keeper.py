"""IPOPT's iteration callback (sloshgen.ocp.nlp.FeasibleKeeper), fed iterates by hand: it keeps
the best feasible one, stops a solve whose feasible cost has stalled (and no other), and stops an
elastic solve at the first iterate that needs no bound moved when asked to."""

import casadi as ca
import numpy as np
import pytest

from sloshgen.ocp import nlp


def _keeper(stop_below=None):
    return nlp.FeasibleKeeper(1, 1, np.array([0.0]), np.array([1.0]), stop_below)


def _step(k, f, g, x=0.0):
    return k.eval([ca.DM([x]), ca.DM(f), ca.DM([g])])[0]


def test_the_best_feasible_iterate_is_kept():
    k = _keeper()
    for f, g in ((5.0, 2.0), (4.0, 0.5), (3.0, 1.5), (4.5, 0.2)):  # the third is outside g <= 1
        assert _step(k, f, g, x=f) == 0
    assert k.best[0] == 4.0 and k.best[3] == 1 and not k.stalled


def test_a_feasible_cost_that_stalls_stops_the_solve_and_only_then():
    K = nlp.STALL_ITERATIONS
    k = _keeper()
    for i in range(3 * K):  # infeasible, the cost falling: IPOPT is getting somewhere
        assert _step(k, 100.0 - i, 2.0) == 0
    for i in range(3 * K):  # feasible, each better by 1e-4 of the cost: still getting somewhere
        assert _step(k, 10.0 * (1 - 1e-4 * i), 0.5) == 0
    # feasible cost flat, the iterates beyond the band (IPOPT moving far from it): not a stall
    now = k.best[0]
    for i in range(3 * K):
        assert _step(k, now * (1 + 0.5 * (i % 2)), 0.5 if i % 2 == 0 else 2.0) == 0
    # every iterate within the band of the flat best: stopped once the window is full of them
    n = 0
    while _step(k, now * (1 + 1e-6 * (n % 3)), 0.5 if n % 2 else 1.2) == 0:
        n += 1
        assert n <= K + 1
    assert k.stalled and n >= K - 1 and k.best[0] == now


def test_an_elastic_solve_stops_at_the_first_iterate_needing_no_relaxation():
    k = _keeper(stop_below=1e-5)
    assert _step(k, 1e-3, 0.5) == 0  # feasible, but bounds still relaxed by 1e-3
    assert _step(k, 1e-6, 1.5) == 0  # small enough, but outside a constraint
    assert _step(k, 1e-6, 0.5) == 1 and k.reached and k.best[0] == 1e-6
    assert _keeper().stop_below is None


def test_a_signal_inside_the_callback_stops_ipopt_and_is_raised_after_it():
    """Ctrl-C arriving while IPOPT runs the callback: raised there, its exception would be printed
    by CasADi's binding with a traceback and lost (seen once in tests/test_interrupts.py). It is
    held instead: the callback asks IPOPT to stop and check_terminated raises it after the solve."""
    import signal

    from sloshgen.errors import TERMINATION, check_terminated

    k = _keeper()
    real = k._iterate

    def interrupted(arg):
        signal.raise_signal(signal.SIGINT)  # what a Ctrl-C in the middle of the callback does
        return real(arg)
    k._iterate = interrupted
    before = signal.signal(signal.SIGINT, signal.default_int_handler)
    try:
        assert _step(k, 5.0, 0.5) == 1 and TERMINATION["interrupted"]
        with pytest.raises(KeyboardInterrupt):
            check_terminated()
    finally:
        signal.signal(signal.SIGINT, before)
        TERMINATION["interrupted"] = False
    assert signal.getsignal(signal.SIGINT) is before
    k._iterate = real
    assert _step(k, 4.0, 0.5) == 0  # the next iterate, no signal: IPOPT goes on
