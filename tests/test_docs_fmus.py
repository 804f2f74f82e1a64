"""docs/fmus.md is its generator's output (the FMU variable reference generated from the interface tables, the
plant's start values those of the paper's case, given by docs/generate.py: nothing under ipoc_cosim/fmu/ knows
the paper)."""
from __future__ import annotations

import importlib.util
from pathlib import Path

from ipoc_cosim.fmu.docs import MARKDOWN_COMMAND, markdown
from ipoc_cosim.fmu.interface import plant_interface
from ipoc_cosim.params import Params

ROOT = Path(__file__).resolve().parent.parent
DOC = ROOT / "docs" / "fmus.md"


def _generate():
    spec = importlib.util.spec_from_file_location("docs_generate", ROOT / "docs" / "generate.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_committed_reference_is_the_generators_output():
    text = _generate().fmus_markdown()
    assert DOC.read_text(encoding="utf-8") == text, f"docs/fmus.md is stale: run {MARKDOWN_COMMAND}"
    assert MARKDOWN_COMMAND in text and "| 17 | `der(dphi)` |" in text
    assert "| 11 | `phi0` | Real | parameter | fixed | exact | rad | `0.5235987755982988` |" in text  # the paper's x0


def test_the_plant_table_shows_the_plant_it_is_given():
    other = markdown(plant_interface(Params(m0=2.0, m1=0.4, l=0.5, g=9.7), (0.0, 0.0, 0.1, 0.0), 1e-3), "Note.")
    assert "| 5 | `m0` | Real | parameter | fixed | exact | kg | `2.0` |" in other
    assert "| 11 | `phi0` | Real | parameter | fixed | exact | rad | `0.1` |" in other and "Exchange). Note." in other
