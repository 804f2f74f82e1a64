"""``python -m ipoc_cosim.fmu --markdown``: print the FMUs' variable reference (docs/fmus.md)."""
from .docs import main

raise SystemExit(main())
