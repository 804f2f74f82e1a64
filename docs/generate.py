"""Regenerate what docs/ and bench/README.md quote from a command (``make docs``); tests check each part.

* ``docs/design.md``: between ``<!-- BEGIN: <command> -->`` and ``<!-- END: <command> -->`` the table that
  ``ipoc-cosim run`` and ``ipoc-cosim run --model paper`` print (``tests/test_figures.py`` compares with a
  fresh run);
* ``docs/fmus.md``: :func:`ipoc_cosim.fmu.docs.markdown` of the paper's plant (``python docs/generate.py --fmus``
  writes it alone; ``tests/test_docs_fmus.py``);
* ``bench/README.md``: ``python -m bench --report`` (the tables of ``bench/results.json`` and how to read
  them; ``tests/test_docs.py``).

Usage: ``python docs/generate.py [--no-run | --fmus]`` (``--no-run``: skip the two ``run`` tables, about 45 s;
``--fmus``: docs/fmus.md only).
"""
from __future__ import annotations

import argparse
import re
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
DESIGN = ROOT / "docs" / "design.md"
BENCH_README = ROOT / "bench" / "README.md"
#: The commands whose printed table docs/design.md shows (the block names in its markers).
RUN_TABLES = {"ipoc-cosim run": (), "ipoc-cosim run --model paper": ("--model", "paper")}



def run_table(out_dir: Path, *extra: str) -> str:
    """The markdown table ``ipoc-cosim run [extra]`` prints (its stdout lines starting with '|')."""
    proc = subprocess.run([sys.executable, "-m", "ipoc_cosim.cli", "run", "--quiet", "--out", str(out_dir), *extra],
                          cwd=ROOT, capture_output=True, text=True, timeout=900, check=True)
    return "\n".join(line for line in proc.stdout.splitlines() if line.startswith("|"))


def blocks(text: str) -> dict[str, str]:
    """{command: the text between its BEGIN and END markers, stripped} of a page."""
    found = re.findall(r"<!-- BEGIN: (.+?) -->\n(.*?)<!-- END: \1 -->", text, flags=re.S)
    return {name: body.strip() for name, body in found}


def replace_block(text: str, name: str, body: str) -> str:
    """``text`` with the block ``name`` holding ``body``."""
    begin, end = f"<!-- BEGIN: {name} -->\n", f"<!-- END: {name} -->"
    i, j = text.index(begin) + len(begin), text.index(end)
    return text[:i] + body.strip() + "\n" + text[j:]


def bench_readme() -> str:
    """bench/README.md as it should be now."""
    report = subprocess.run([sys.executable, "-m", "bench", "--report"], cwd=ROOT, capture_output=True, text=True,
                            timeout=300, check=True).stdout
    return report


#: What docs/fmus.md says of the plant table's start values.
FMUS_STARTS_NOTE = ("Start values: the paper's case (`ipoc_cosim.paper.PAPER`) and h_max = 1 ms, as "
                    "`ipoc-cosim build` builds it; `build_plant_fmu(dest, params=..., x0=..., h_max=...)` builds "
                    "another.")


def fmus_markdown() -> str:
    """docs/fmus.md as it should be now: the variable reference with the paper's plant."""
    from ipoc_cosim.fmu.docs import markdown
    from ipoc_cosim.fmu.interface import plant_interface
    from ipoc_cosim.paper import PAPER

    return markdown(plant_interface(PAPER.params, PAPER.x0, 1e-3), FMUS_STARTS_NOTE)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--no-run", action="store_true", help="skip the tables of ipoc-cosim run (docs/design.md)")
    ap.add_argument("--fmus", action="store_true", help="write docs/fmus.md only")
    args = ap.parse_args(argv)
    if args.fmus:
        (ROOT / "docs" / "fmus.md").write_text(fmus_markdown(), encoding="utf-8")
        print("wrote docs/fmus.md")
        return 0
    if not args.no_run:
        text = DESIGN.read_text(encoding="utf-8")
        with tempfile.TemporaryDirectory(prefix="ipoc_docs_") as tmp:
            for k, (name, extra) in enumerate(RUN_TABLES.items()):
                text = replace_block(text, name, run_table(Path(tmp) / f"run{k}", *extra))
        DESIGN.write_text(text, encoding="utf-8")
        print(f"wrote {DESIGN.relative_to(ROOT)}")
    (ROOT / "docs" / "fmus.md").write_text(fmus_markdown(), encoding="utf-8")
    BENCH_README.write_text(bench_readme(), encoding="utf-8")
    print("wrote docs/fmus.md, bench/README.md")
    return 0


if __name__ == "__main__":
    sys.exit(main())
