#!/usr/bin/env python3
"""Build the plant FMU and the controller FMUs (default: the paper's designs) into build/fmu/.

Same as ``ipoc-cosim build``; see ``python build_fmu.py --help``.
"""
import sys

from ipoc_cosim.cli import main

if __name__ == "__main__":
    sys.exit(main(["build", *sys.argv[1:]]))
