"""Every FMU source that ships, installed as ``ipoc_cosim._fmu_src`` (read with importlib.resources, never
imported as code): ``python/`` the pythonfmu slave templates and their runtime, ``c/`` the native C sources."""
