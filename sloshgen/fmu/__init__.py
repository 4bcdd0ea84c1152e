"""`sloshgen fmu`: the model and a scenario as a Functional Mock-up Unit (FMI 2.0 or 3.0, Model Exchange
and Co-Simulation), for Simulink, Dymola, OpenModelica, FMPy and any other FMI importer; see
:mod:`sloshgen.fmu.build` and docs/fmu.md."""

from .build import FMI_VERSIONS, KINDS, ME_GAINS, ROD_TOL, VERSIONS, Fmu, Version, build, subject

__all__ = ["FMI_VERSIONS", "KINDS", "ME_GAINS", "ROD_TOL", "VERSIONS", "Fmu", "Version", "build", "subject"]
