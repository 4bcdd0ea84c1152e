"""Optimal control on the generated kernels: direct multiple shooting with RK4, IPOPT.

The dynamics are the verified model, in one of four interchangeable forms (``kernel=``):

* ``compiled`` (the default): each shooting interval and its Jacobian as generated C
  (:mod:`sloshgen.ocp.interval`: the RK4 substeps with their forward sensitivities), one
  ``casadi.external`` call per interval;
* ``external``: the compiled C kernel, ``casadi.external`` with its generated ``jac_``/``fwd1_``/
  ``adj1_`` derivatives, called from an MX graph (the interval's Jacobian by CasADi's MX AD);
* ``sx``: the same model as CasADi SX expressions, the whole NLP expanded to SX;
* ``mx``: the SX ODE function called from an MX graph (CasADi's VM, no expansion).

Transcription (the study's ``transcription``): direct multiple shooting by default. Each of
``intervals`` control intervals integrates the model with ``substeps`` classical RK4 steps, the
same scheme as ``sloshgen simulate``'s rk4 and the C driver, so a solution is replayed exactly by
those and, to RK4 accuracy, by DOP853. Multiple shooting is the default: the node states stay on
the model's trajectory, so the rigid programme is a good start, and the NLP is a quarter of the
size. ``radau``: Radau IIA collocation of degree ``degree`` on the same grid
(:mod:`sloshgen.ocp.collocation`), the second transcription, which checks that an optimum is not the
transcription's; it starts from the shooting optimum.

Scaling: every node state is ``x = s * z`` with ``s`` the largest magnitude of that component along
the warm start (at least its natural scale: 1 for quaternions and rates, 1 m or 1 m/s for
position and velocity), controls are normalised by their bounds, time by the rigid solution's.
Hessian (the study's ``hessian``): L-BFGS (``limited-memory``) for every kernel form; the
compiled shooting intervals carry first derivatives only. Collocation offers ``exact``, from the
compiled second derivatives of the right-hand side.

Warm start: the rigid-body (frozen propellant) optimum of the same manoeuvre, solved first with
exact Hessian, replayed on the slosh model node by node.

The package, one idea a module, each looking only at those above it in this list:

* :mod:`~sloshgen.ocp.problem`: the problem (:class:`Problem`, :func:`setup`), its members, the
  control's place in the inputs, the slosh quantities;
* :mod:`~sloshgen.ocp.constraints`: the constraints as declared records (rate, path, terminal),
  the terminal cost and measures;
* :mod:`~sloshgen.ocp.nlp`: the NLP on any transcription, solved by IPOPT (:class:`Solution`);
* :mod:`~sloshgen.ocp.interval`: the compiled libraries (generated C) of both transcriptions;
* :mod:`~sloshgen.ocp.shooting`, :mod:`~sloshgen.ocp.collocation`: the two transcriptions;
* :mod:`~sloshgen.ocp.rigid`: the rigid-body optimum; :mod:`~sloshgen.ocp.solve`: the slosh-aware one;
* :mod:`~sloshgen.ocp.diagnose`: a study no programme can fly (a steady moment beyond the torque's
  bound, a horizon too short for the rigid body), refused before the solve;
* :mod:`~sloshgen.ocp.replay`: an optimum flown by the simulator;
* :mod:`~sloshgen.ocp.certificate`: every constraint judged on a dense adaptive replay, and the mesh
  refinement where one is exceeded.
"""

from .certificate import Certificate, Finding, certify, control_jumps, refine, refined
from .collocation import collocation_defects, collocation_function, collocation_guess, radau
from .constraints import (
    Constraint,
    bounding_keys,
    end_conditions,
    slosh_path,
    study_constraints,
    terminal_cost,
    terminal_measures,
)
from .diagnose import Spread, moment_spread, rigid_min_time
from .diagnose import before as diagnose_before
from .diagnose import pair as diagnose_pair
from .diagnose import report as diagnose_report
from .nlp import Solution, ipopt_options
from .problem import (
    KERNELS,
    Member,
    Problem,
    check_reachable,
    control_inputs,
    ensemble,
    every_member,
    members_of,
    model_rhs,
    nominal_member,
    physical_controls,
    pitch_symmetric,
    quat_conj_mul,
    resolve_axes,
    setup,
    slosh_terms,
    study_vehicle,
    target_quaternion,
)
from .replay import Replay, replay, replay_scenario, replay_table
from .rigid import rigid_properties, rigid_torque, solve_rigid
from .shooting import initial_guess_from, interval_function, interval_functions, rk4_interval, state_scale
from .solve import solve, why_infeasible

__all__ = [
    "Certificate", "Constraint", "Finding", "KERNELS", "Member", "Problem", "Replay", "Solution", "Spread",
    "bounding_keys", "certify", "check_reachable", "collocation_defects", "collocation_function",
    "collocation_guess", "control_inputs", "control_jumps", "diagnose_before", "diagnose_pair", "diagnose_report",
    "end_conditions", "ensemble", "every_member", "initial_guess_from", "interval_function", "interval_functions",
    "ipopt_options", "members_of", "model_rhs", "moment_spread", "nominal_member", "physical_controls",
    "pitch_symmetric", "quat_conj_mul",
    "radau", "refine", "refined", "replay", "replay_scenario", "replay_table", "resolve_axes", "rigid_min_time",
    "rigid_properties", "rigid_torque", "rk4_interval", "setup", "slosh_path", "slosh_terms", "solve",
    "solve_rigid", "state_scale", "study_constraints", "study_vehicle", "target_quaternion", "terminal_cost",
    "terminal_measures", "why_infeasible",
]
