"""Sweeps: many closed-loop runs over initial states and plant parameters, serially or on Dask.

::

    from ipoc_cosim.paper import paper_designs
    from ipoc_cosim.sweep import SweepSettings, SweepSpec, run_sweep

    spec = SweepSpec.from_text({"phi0": "-pi/3:pi/3:15", "dphi0": "-6:6:15", "x_d0": 0, "dx_d0": 0,
                                "m0": 1.5, "m1": 0.3, "l": 0.3})
    report = run_sweep(spec, paper_designs(), "results/sweep", settings=SweepSettings(stop=10.0))
    report.table()["stabilised"]

Modules: :mod:`.spec` (axes, sample, settings, validation), :mod:`.evaluate` (one point, classification,
the per-sweep worker cache of Masters), :mod:`.batch` (the batch engine: many points at once in numpy),
:mod:`.runner` (a sweep run: checks, resume, tables, Ctrl-C), :mod:`.execution` (how it runs: the
options), :mod:`.report` (what it did), :mod:`.keys` (the settings key), :mod:`.work` (what the executors
share), :mod:`.serial` and :mod:`.dask_run` (the executors), :mod:`.cluster` (local cluster, scheduler
addresses), :mod:`.vetting` (which workers may run the sweep, enforced by a Dask resource), :mod:`.probe`
(the worker check, sent by value), :mod:`.fingerprint` (the code fingerprint), :mod:`.store` (files),
:mod:`.region` (the certified region drawn on the figure), :mod:`.roa` (region-of-attraction areas),
:mod:`.conservatism` (how conservative the certified region is), :mod:`.figures` (heat maps),
:mod:`.worker_setup` (the local cluster's worker preload: SIGINT ignored). The ``ipoc-cosim sweep``
subcommand is :mod:`ipoc_cosim.cli.cmd_sweep`; the progress bar :mod:`ipoc_cosim.progress`.
"""
from __future__ import annotations

from .._lazy import lazy_exports

# Names are imported on first use (PEP 562), so that ``ipoc_cosim.cli.cmd_sweep`` (imported when the CLI
# builds its parser) does not load the co-simulation master and fmpy.
_EXPORTS: dict[str, str] = {
    **dict.fromkeys(("Job", "classify", "clear_cache", "run_batch"), "evaluate"),
    **dict.fromkeys(("Execution", "SchedulerLost", "SweepInterrupted", "SweepReport", "auto_batch_size",
                     "design_fingerprint", "run_sweep", "sweep_key"), "runner"),
    **dict.fromkeys(("default_workers", "local_cluster", "scheduler_target"), "cluster"),
    **dict.fromkeys(("code_fingerprint",), "fingerprint"),
    **dict.fromkeys(("AXES", "Axis", "STATUSES", "SweepSettings", "SweepSpec", "parse_axis"), "spec"),
    **dict.fromkeys(("COLUMN_NAMES", "COLUMNS", "NUMERIC_COLUMNS", "Store", "read_parquet_settings", "read_results"),
                    "store"),
    **dict.fromkeys(("CertifiedRegion", "certified_region"), "region"),
}
__all__ = sorted(_EXPORTS)


__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS, globals())
