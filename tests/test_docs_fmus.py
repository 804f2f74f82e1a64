"""docs/fmus.md is the output of its command (the FMU variable reference generated from the interface tables)."""
from __future__ import annotations

import subprocess
import sys
from pathlib import Path

from ipoc_cosim.fmu.docs import MARKDOWN_COMMAND, markdown

DOC = Path(__file__).resolve().parent.parent / "docs" / "fmus.md"


def test_committed_reference_is_the_commands_output():
    out = subprocess.run([sys.executable, "-m", "ipoc_cosim.fmu", "--markdown"], capture_output=True, text=True,
                         check=True, timeout=60)
    assert out.stderr == ""
    assert out.stdout == markdown()
    assert DOC.read_text(encoding="utf-8") == out.stdout, f"docs/fmus.md is stale: run {MARKDOWN_COMMAND}"
    assert MARKDOWN_COMMAND in out.stdout and "| 17 | `der(dphi)` |" in out.stdout
