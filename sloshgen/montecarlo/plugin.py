"""The Dask worker plugin of a Monte Carlo study (imported by the Dask path only: a serial study
does not import distributed)."""

from __future__ import annotations

from distributed.diagnostics.plugin import WorkerPlugin

from .batch import StudyPlugin


class DaskStudyPlugin(StudyPlugin, WorkerPlugin):
    """:class:`~sloshgen.montecarlo.batch.StudyPlugin` as distributed registers it: installed on
    every worker of the cluster, the ones that join or replace a dead one later included."""
