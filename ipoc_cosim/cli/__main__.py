"""``python -m ipoc_cosim.cli``: the ``ipoc-cosim`` console script."""
import sys

from . import main

sys.exit(main())
