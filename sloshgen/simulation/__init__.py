"""Simulation: the ``sloshgen simulate`` command's API (:func:`simulate`, :class:`Simulation`) and
what it is made of, each in its own module:

* :mod:`~sloshgen.simulation.trajectory`: the trajectory and the integration's error (a leaf);
* :mod:`~sloshgen.simulation.engine`: the C engine (RK4 and DOP853 around the kernels; its
  templates in ``templates/``), its tree and the standalone driver of ``--c-driver``;
* :mod:`~sloshgen.simulation.reference`: the Python reference integrators and CVODES;
* :mod:`~sloshgen.simulation.run`: one scenario end to end on either;
* :mod:`~sloshgen.simulation.results`: outputs and plots;
* :mod:`~sloshgen.simulation.command`: the command as one library call.
"""

from .command import Simulation, simulate

__all__ = ["Simulation", "simulate"]
