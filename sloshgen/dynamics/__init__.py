"""The model under a scenario, without an integrator: what every engine feeds the kernels.

* :mod:`~sloshgen.dynamics.theta`: the scenario's numbers as the runtime vector theta, and the
  scenario *shape* (everything but those numbers);
* :mod:`~sloshgen.dynamics.functions`: the CasADi scenario functions of a shape (inputs, Baumgarte
  stabilisation, projection, attitude) that feed the ``<model>_ode`` kernel of eqs. (1)/(2);
* :mod:`~sloshgen.dynamics.attitude`: attitude conversions, named by direction;
* :mod:`~sloshgen.dynamics.initial`: the initial state on the constraints.
"""

from .functions import ScenarioFunctions, ScenarioShape, offsets, program_sx, scenario_functions, thrust_body
from .initial import bob_direction, initial_attitude, initial_state
from .theta import shape_key, theta_of

__all__ = ["ScenarioFunctions", "ScenarioShape", "bob_direction", "initial_attitude", "initial_state", "offsets",
           "program_sx", "scenario_functions", "shape_key", "theta_of", "thrust_body"]
