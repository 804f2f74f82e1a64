"""Building, describing and checking ipoc_cosim's FMUs (see the submodules)."""
