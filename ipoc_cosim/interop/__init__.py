"""Interoperability with other FMI tools: libcosim as a second importer (:mod:`.libcosim`), the
``export-ssp`` command (:mod:`.command`) and what a non-Python host needs to load a pythonfmu FMU
(:mod:`.native`). SSP/OSP reading and export live in :mod:`ipoc_cosim.ssp`.
"""
