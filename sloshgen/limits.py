"""Size limits of every command, decided once here and refused above in one line.

They keep a request within what the 2-core, 24 GiB machine this project targets can finish: the
generated C grows with the square of the pendulum count, a trajectory's memory with its samples.
"""

#: Pendulums (tanks) in one model: the N = 64 ODE kernel is ~40 MB of C and minutes of gcc.
MAX_PENDULUMS = 64

#: Output samples of one simulation: x, u, p and the derived columns of 10^6 samples stay
#: below ~2 GB for N = 10.
MAX_OUTPUT_SAMPLES = 1_000_000

#: Fixed steps (RK4) of one simulation or replay: 10^8 steps is about an hour on the Python path.
MAX_STEPS = 100_000_000

#: Steps of the adaptive C integrator between two restarts (output times, kinks): beyond it a
#: run is stopped as diverging rather than left running for hours.
MAX_SEGMENT_STEPS = 1_000_000

#: Threads of one C engine call (a Monte Carlo batch): the size of the engine's thread pool.
MAX_THREADS = 64

#: Runs of one Monte Carlo study.
MAX_RUNS = 1_000_000

#: Characters of a model or tank name (it becomes C identifiers, file and directory names).
MAX_NAME = 48

#: Constraint residuals of a run, relative to their scale (|r_da|^2 - l^2 to l^2, r_da . r-dot_da
#: - l l-dot to l^2 times 1 rad/s, the attitude's |q|^2 - 1 or |C^T C - I| as they are): above
#: CONSTRAINT_TOL a constraint is reported violated, above CONSTRAINT_FAIL the run fails (exit 1:
#: the trajectory is no longer that of rigid rods).
CONSTRAINT_TOL = 1e-6
CONSTRAINT_FAIL = 1e-3

#: Relative drift of an invariant the scenario conserves (energy, momenta) above which it is
#: reported violated: this floor, or 10^4 times an adaptive integrator's rtol if that is larger.
INVARIANT_TOL = 1e-6

#: Physical magnitudes a vehicle or scenario may give, in SI units: beyond them a number is a
#: typing slip (a mass of 9.2e18 kg) or overflows the model's products (an inertia of 1e308).
MIN_MASS, MAX_MASS = 1e-6, 1e9  # kg: a bob, a body
MAX_INERTIA = 1e18  # kg m^2: room for the heavy-body limits the tests take (1e15)
MIN_LENGTH, MAX_LENGTH = 1e-3, 1e3  # m: a pendulum's rod
MAX_DISTANCE = 1e9  # m: suspension points, centres of mass, positions
MAX_FORCE = 1e9  # N: a settling force (a launcher's first stage gives 1e7)
MAX_DAMPING = 1e3  # 1/s: a slosh damping rate c = 2 zeta omega
#: rad/s: an initial body rate or a bob's rate across its rod. 100 rad/s (955 rpm) is beyond any
#: spacecraft's spin; above it an adaptive integrator's steps shrink without bound (1e6 rad/s ran
#: for hours) and RK4's step no longer resolves a turn
MAX_RATE = 100.0

#: Knots of one program (a force, moment or gimbal table): each is an expression in the generated
#: scenario functions.
MAX_KNOTS = 10_000

#: Bytes of one configuration file: a mission of a few hundred tanks and programs fits in far less.
MAX_CONFIG_BYTES = 8 * 2 ** 20
