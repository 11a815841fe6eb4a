"""Studies of many runs: a study file (TOML) swept over axes, each case run as a Dask task (issue 14).

Modules: ``spec`` (the study file's schema and validation), ``axes`` (its sweep axes' checks), ``cases`` (the
sweep expanded, each case's vehicle and track resolved, case ids), ``run`` (one case's steps and files, on a
worker), ``execute`` (the Dask side: cluster, submission, resume, progress), ``summary`` (the summary table and its
figures), ``campaign`` (a campaign of recorded logs: its file, validated, and its cases) and ``logs`` (one log
identified, on a worker: its files and fit figures).

The Python face::

    import auscultador as au
    df = au.Study.from_toml("study.toml").run(out="results")        # a LocalCluster on this machine
    df = au.Study.from_toml("study.toml").run(client=my_client)     # or a distributed.Client of yours
    df = au.study.Campaign.from_toml("campaign.toml").run(out="out")  # recorded logs ([[log]] tables) identified
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from .campaign import Campaign, CampaignSpec, load_campaign
from .spec import STEPS, StudySpec, load_study

__all__ = ["STEPS", "Campaign", "CampaignSpec", "Study", "StudySpec", "load_campaign", "load_study"]


@dataclass(frozen=True)
class Study:
    """A validated study (see :mod:`auscultador.study.spec` for the file's schema)."""

    spec: StudySpec

    @classmethod
    def from_toml(cls, path: str | Path) -> Study:
        """Read and validate a study file.

        Raises
        ------
        InputError
            For a malformed entry (naming the file, the line and the key).
        """
        return cls(load_study(path))

    @property
    def default_out(self) -> Path:
        """The output folder used when none is given: ``<study file stem>.out`` next to the study file."""
        return self.spec.path.with_name(self.spec.path.stem + ".out")

    def cases(self) -> list[dict]:
        """Every case, resolved (ids, axis values, vehicle and track texts)."""
        from .cases import resolve_cases

        return resolve_cases(self.spec)

    def run(self, client=None, out: str | Path | None = None, scheduler: str | None = None,
            workers: int | None = None, progress: bool = False, retry_failed: bool = False):
        """Run the cases not yet complete in ``out`` and return the summary as a pandas DataFrame.

        Parameters
        ----------
        client
            A ``distributed.Client``; ``None`` starts a ``LocalCluster`` (or connects to ``scheduler``) for the
            run and closes it afterwards.
        out
            Output folder (default :attr:`default_out`).
        scheduler
            Address of a running ``dask scheduler`` (when ``client`` is ``None``).
        workers
            Worker processes of the ``LocalCluster`` (default one per core).
        progress
            Print live counts on stderr.
        retry_failed
            Run again the cases that failed in their own steps (by default a recorded failure is final).

        Returns
        -------
        pandas.DataFrame
            One row per case: ``case``, the axes, ``status``, ``error``, ``wall_s``, the figures.
        """
        from .execute import run_study

        return run_study(self.spec, out if out is not None else self.default_out, client=client,
                         scheduler=scheduler, workers=workers, progress=progress,
                         retry_failed=retry_failed)
