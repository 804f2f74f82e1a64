"""Interoperability with other FMI tools: libcosim as a second importer (:mod:`.libcosim`) and
what a non-Python host needs to load a pythonfmu FMU
(:mod:`.libpython`). SSP/OSP reading and export live in :mod:`ipoc_cosim.ssp`,
the ``export-ssp`` command in :mod:`ipoc_cosim.cli.cmd_export_ssp`.
"""

__all__: list[str] = []  # a namespace only: import its submodules
