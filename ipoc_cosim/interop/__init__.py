"""Interoperability with other FMI tools: libcosim as a second importer (:mod:`.libcosim`), the
``export-ssp`` command (:mod:`.command`) and what a non-Python host needs to load a pythonfmu FMU
(:mod:`.native`). SSP/OSP export lives in :mod:`ipoc_cosim.ssp`, SSP reading in :mod:`ipoc_cosim.cosim.ssp`.
"""
