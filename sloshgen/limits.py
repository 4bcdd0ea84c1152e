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
