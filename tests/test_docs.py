"""The README is a front door (short, no number a command could change) and every generated page is its
generator's output now (docs/generate.py; the tables of ``ipoc-cosim run`` in docs/design.md are checked
against a fresh run in tests/test_figures.py, which runs it anyway)."""
from __future__ import annotations

import importlib.util
import re
import tomllib
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
README = ROOT / "README.md"


def _generator():
    spec = importlib.util.spec_from_file_location("docs_generate", ROOT / "docs" / "generate.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _prose_numbers(text: str) -> set[str]:
    """The numbers of a markdown page outside code blocks, inline code and link targets."""
    text = re.sub(r"```.*?```", "", text, flags=re.S)
    text = re.sub(r"\]\([^)]*\)", "]", text)
    text = re.sub(r"`[^`]*`", "", text)
    return set(re.findall(r"(?<![\w.])\d+(?:\.\d+)?", text))


def _allowed() -> dict[str, str]:
    """Every number the README may quote, with where it comes from; each is checked where it can be."""
    from ipoc_cosim.cli import _args, build_parser
    from ipoc_cosim.paper import ALPHA, LAM, PAPER

    run = build_parser().parse_args(["run"])
    project = tomllib.loads((ROOT / "pyproject.toml").read_text(encoding="utf-8"))["project"]
    assert project["requires-python"] == ">=3.11"
    assert (ALPHA, LAM, PAPER.params.g) == (0.9, 7.0, 9.81)
    assert (run.stop, run.step) == (20.0, 1e-3)
    assert (_args.EXIT_FAILURE, _args.EXIT_USAGE, _args.EXIT_DIVERGED, _args.EXIT_SIGINT, _args.EXIT_SIGTERM) == (
        1, 2, 3, 130, 143)
    return {
        "3.11": "requires-python", "0.9": "paper.ALPHA", "7": "paper.LAM", "9.81": "paper.PAPER.params.g",
        "20": "run --stop default (s)", "1": "run --step default (ms); Theorem 1; exit code 1",
        "0": "exit code 0", "2": "exit code 2; Theorem 2; Fig. 2", "3": "exit code 3", "130": "SIGINT exit",
        "143": "SIGTERM exit", "4": "eq. (4); Fig. 4", "6": "Fig. 6", "2.0": "FMI 2.0", "3.0": "FMI 3.0",
        "64": "x86-64 (the platform's name)", "1.0": "SSP 1.0",
        "2023": "the paper's year", "13": "the paper's volume", "4.0": "CC-BY 4.0", "10.48084": "the paper's DOI",
    }


def test_the_readme_is_short():
    assert len(README.read_text(encoding="utf-8").splitlines()) <= 150


def test_the_readme_quotes_no_volatile_number():
    numbers = _prose_numbers(README.read_text(encoding="utf-8"))
    stray = sorted(numbers - set(_allowed()))
    assert stray == [], (f"README numbers not backed by a constant: {stray}; put results in a generated docs page "
                         f"(docs/generate.py) or add the number with its source to _allowed()")


def test_the_prose_number_finder_finds_numbers():
    assert _prose_numbers("a 0.395 m peak, `0.1` and [x](a/1.5.md), ```\n7\n```, 2.9 s") == {"0.395", "2.9"}


def test_bench_readme_is_the_report_of_the_stored_results():
    assert (ROOT / "bench" / "README.md").read_text(encoding="utf-8") == _generator().bench_readme()


#: Pages linked before the branch that writes them is merged (native: docs/native-fmus.md); emptied at merge.
PENDING_PAGES: set[str] = set()


@pytest.mark.parametrize("page", ["README.md", *(f"docs/{p.name}" for p in sorted((ROOT / "docs").glob("*.md"))),
                                  "bench/README.md"])
def test_relative_links_resolve(page):
    path = ROOT / page
    for target in re.findall(r"\]\(([^)#\s]+)(?:#[^)]*)?\)", path.read_text(encoding="utf-8")):
        if "://" in target:
            continue
        resolved = (path.parent / target).resolve()
        rel = resolved.relative_to(ROOT).as_posix()
        assert resolved.exists() or rel in PENDING_PAGES, f"{page}: broken link {target}"


def test_pending_pages_are_still_pending():
    present = sorted(p for p in PENDING_PAGES if (ROOT / p).exists())
    assert present == [], f"now present, drop from PENDING_PAGES: {present}"


def test_the_design_page_has_both_run_tables():
    blocks = _generator().blocks((ROOT / "docs" / "design.md").read_text(encoding="utf-8"))
    assert set(blocks) == set(_generator().RUN_TABLES)
    for body in blocks.values():
        rows = body.splitlines()
        assert rows[0].startswith("| design |") and len(rows) >= 4, body


# ---- the numbers docs/design.md quotes from `ipoc-cosim design` ---------------------------------------------

_NUM = r"([-+]?\d+(?:\.\d+)?(?:e[-+]?\d+)?)"
#: (command, the number in its output, the same number quoted in docs/design.md)
DESIGN_NUMBERS = [
    (["design", "--max-alpha", "--g", "0.3"], rf"alpha = {_NUM}", rf"the largest α is {_NUM}"),
    (["design"], rf"poles .*\+{_NUM}$", rf"unstable open-loop pole is {_NUM} rad/s"),
    (["design", "--max-alpha", "--g", "0.3"], rf"poles .*\+{_NUM}$", rf"{_NUM} rad/s with `--g 0.3`"),
    (["design"], rf"over the box {_NUM}", rf"reproduces eq\. \(4\) to {_NUM} over the box"),
    (["design", "--model", "paper"], rf"over the box {_NUM}", rf"misses it by ≈ {_NUM}"),
    (["design"], rf"reaches \|phi\| <= {_NUM} rad", rf"reaches \|φ\| ≤ {_NUM} rad"),
    (["design"], rf"\|dphi\| <= {_NUM} rad/s: NOT", rf"\|φ̇\| ≤ {_NUM} rad/s, far"),
    (["design", "--max-alpha", "--region"], rf"alpha = {_NUM}", rf"\*\*α = {_NUM}\*\*"),
    (["design", "--max-alpha"], rf"alpha = {_NUM}", rf"`max_alpha`: {_NUM} with λ = 7"),
    (["design", "--max-alpha", "--no-lambda"], rf"alpha = {_NUM}", rf"{_NUM} without the output bound"),
    (["design", "--theorem", "1"], rf"over {_NUM} LMIs", rf"the {_NUM} `ipoc-cosim design --theorem 1` prints"),
]


def _agrees(quoted: str, printed: float) -> bool:
    """The quoted number is the printed one rounded to the digits quoted (``≈ 12`` for 1.2e+01)."""
    mantissa = quoted.lower().split("e")[0]
    decimals = len(mantissa.split(".")[1]) if "." in mantissa else 0
    scale = 10 ** int(quoted.lower().split("e")[1]) if "e" in quoted.lower() else 1
    return abs(float(quoted) - printed) <= 0.5 * 10 ** -decimals * scale * (1 + 1e-9)


def test_the_agreement_rule():
    assert _agrees("0.194", 0.194336) and _agrees("12", 11.7) and _agrees("5.7e-14", 5.72e-14)
    assert not _agrees("0.195", 0.194336) and not _agrees("6e-14", 5.4e-14)


@pytest.mark.slow
@pytest.mark.parametrize("argv, printed, quoted", DESIGN_NUMBERS, ids=lambda v: " ".join(v) if isinstance(v, list)
                         else None)
def test_design_page_numbers_are_what_design_prints(argv, printed, quoted, capsys):
    from ipoc_cosim.cli import main

    assert main(argv) == 0
    out = capsys.readouterr().out
    got = re.search(printed, out, flags=re.M)
    page = re.search(quoted, (ROOT / "docs" / "design.md").read_text(encoding="utf-8"))
    assert got and page, (argv, printed, quoted)
    assert _agrees(page.group(1), float(got.group(1))), f"docs/design.md says {page.group(1)}, {argv} prints {got.group(1)}"


# ---- docs/sweeps.md: the sweep's outcome table and region lines, the RoA block --------------------------
SWEEPS = ROOT / "docs" / "sweeps.md"
_LABELS = {"Theorem 1": "theorem1", "Theorem 2": "theorem2", "LQR": "lqr"}


def _text_blocks(text: str) -> list[list[str]]:
    return [block.strip("\n").splitlines() for block in re.findall(r"```text\n(.*?)```", text, flags=re.S)]


def test_the_roa_block_is_what_the_stored_roa_file_prints():
    from ipoc_cosim.sweep.roa import read_roa, roa_lines

    areas = read_roa(ROOT / "docs" / "roa_paper_designs.json")
    assert [a.controller for a in areas] == ["theorem1", "theorem2", "lqr"] and all(a.points == 10_000 for a in areas)
    text = SWEEPS.read_text(encoding="utf-8")
    assert roa_lines(areas) in _text_blocks(text)
    assert "converged / certified =" not in text          # the old ratio is explained, no longer quoted as a measure
    t2 = {a.controller: a for a in areas}["theorem2"]
    assert t2.ellipsoid_stabilised < t2.ellipsoid_inside  # "not all of them are stabilised"


@pytest.mark.slow
def test_the_sweep_table_and_region_lines_are_what_the_default_grid_gives(tmp_path, capsys):
    """The default grid rerun serially on the batch engine (bit-identical to the FMU engine: test_sweep.py)."""
    from ipoc_cosim.cli import main

    assert main(["sweep", "--engine", "batch", "--serial", "--quiet", "--no-figure", "--out", str(tmp_path)]) == 0
    printed = capsys.readouterr().out.splitlines()
    text = SWEEPS.read_text(encoding="utf-8")
    table = re.search(r"\| controller \| stabilised \| diverged \| track limit \(1 m\) exceeded \| left the box \|\n"
                      r"\|[-|]+\|\n((?:\|.*\|\n)+)", text)
    assert table, "the outcome table is missing from docs/sweeps.md"
    rows = [[c.strip() for c in line.strip("|").split("|")] for line in table[1].splitlines()]
    assert [r[0] for r in rows] == list(_LABELS)
    for label, stabilised, diverged, track, box in rows:
        n_stab, n_all = stabilised.split(" / ")
        line = next(p for p in printed if p.split()[:1] == [_LABELS[label]] and " points: " in p)
        assert (f"{n_all} points: {n_stab} stabilised" in line and f" {diverged} diverged" in line
                and f"track limit exceeded {track}, left the box {box}" in line), (label, line)
    region = next(b for b in _text_blocks(text) if "certified region" in b[0])
    assert all(line in printed for line in region), "\n".join(printed)


# ---- the README's "Where to change what" table ------------------------------------------------------------
#: Each row (by the start of its first column) → (a module it names, words its docstring must hold): what the
#: row says the place holds, as a fact a reader can check. A new row needs its claim here.
WHERE_CLAIMS: dict[str, tuple[str, tuple[str, ...]]] = {
    "the plant, eq. (4)": ("plant.py", ("eq. (4)", "rk4", "imports nothing from the package")),
    "premises, memberships": ("memberships.py", ("premise", "memberships")),
    "the LMIs of Theorems 1 and 2": ("lmi.py", ("theorem 1", "theorem 2", "largest decay rate")),
    "certified designs": ("certified_lmi.py", ("certified", "fuzzy lyapunov", "robust", "containment")),
    "the PDC law, the LQR baseline": ("pdc.py", ("pdc law",)),
    "the paper's case": ("paper.py", ("the paper's case", "initial state", "designs")),
    "what a design file holds": ("design.py", ("json",)),
    "the closed-loop wiring": ("closed_loop.py", ("wiring",)),
    "how a run is judged": ("judge.py", ("how a closed-loop run is judged", "limits", "sub-step rule")),
    "the main job": ("experiment.py", ("the main job",)),
    "the FMUs' variables": ("fmu/interface.py", ("every fmu's variables", "every backend")),
    "the checks of a built FMU": ("fmu/validate.py", ("checks of a built fmu", "fmpy's validator", "guid",
                                                      "split by job")),
    "the native FMUs' platforms, FMI 3.0": ("fmu/platforms.py", ("platforms", "compilers")),
    "the co-simulation master": ("cosim/__init__.py", ("co-simulation master", "fmi 3.0")),
    "a work-around for a dependency's defect": ("_compat/__init__.py", ("one module per dependency",
                                                                         "the version", "the test")),
    "SSP 1.0 / OSP files": ("ssp/__init__.py", ("ssp 1.0", "osp")),
    "libcosim, non-Python hosts": ("interop/__init__.py", ("libcosim", "non-python host")),
    "sweeps (Dask)": ("sweep/__init__.py", ("sweeps", "dask")),
    "a command or an option": ("cli/_args.py", ("--set", "plant options")),
    "the package's version": ("version.py", ("version, stated once",)),
    "errors and exit codes": ("errors.py", ("inputerror", "runerror", "exits with code 2", "code 1")),
    "number checks, number syntax": ("checks.py", ("number checks",)),
}


def _where_rows() -> list[tuple[str, list[str]]]:
    """(first column, the backquoted names of the second) of each row of the README's table."""
    section = README.read_text(encoding="utf-8").split("## Where to change what", 1)[1].split("\n## ", 1)[0]
    rows = []
    for line in section.splitlines():
        if line.startswith("| ") and not line.startswith(("| to change", "|---")):
            concept, where = (c.strip() for c in line.strip().strip("|").split(" | ", 1))
            rows.append((concept, re.findall(r"`([^`]+)`", where)))
    return rows


def _resolve(item: str, folders: list[Path]) -> list[Path]:
    """The files or folders a table entry names: from the root, the package, or a folder named before it."""
    pattern = item.replace("<command>", "*")
    found: list[Path] = []
    for base in (ROOT, ROOT / "ipoc_cosim", *folders):
        found += [p for p in base.glob(pattern)] if "*" in pattern else [base / item] if (base / item).exists() else []
    return found


def test_every_row_of_where_to_change_what_names_places_that_exist():
    rows = _where_rows()
    assert len(rows) >= 15
    for concept, items in rows:
        folders: list[Path] = []
        paths = [i for i in items if i.endswith(("/", ".py", ".c", ".h", ".md"))]
        assert paths, concept
        for item in paths:
            found = _resolve(item, folders)
            assert found, f"{concept}: {item} does not exist"
            folders += [p for p in found if p.is_dir()]


def test_every_row_of_where_to_change_what_holds_what_it_says():
    import ast

    rows = dict(_where_rows())
    unclaimed = [c for c in rows if not any(c.startswith(k) for k in WHERE_CLAIMS)]
    assert unclaimed == [], "give these rows a claim in WHERE_CLAIMS"
    for start, (module, words) in WHERE_CLAIMS.items():
        concept = next(c for c in rows if c.startswith(start))
        assert any(i.endswith(module) or module.startswith(i) for i in rows[concept]), (concept, module)
        doc = (ast.get_docstring(ast.parse((ROOT / "ipoc_cosim" / module).read_text(encoding="utf-8"))) or "")
        doc = " ".join(doc.lower().split())
        assert [w for w in words if w not in doc] == [], f"{module}'s docstring does not say so ({concept})"
    # the symbols named beside the modules are theirs
    import ipoc_cosim.design
    import ipoc_cosim.errors

    assert {"Design"} <= set(ipoc_cosim.design.__all__) and {"InputError", "RunError"} <= set(ipoc_cosim.errors.__all__)


def test_the_readme_says_which_fmus_carry_the_python_plant():
    # a pythonfmu FMU carries the kernel package (plant.py among it); a native FMU carries C sources only
    from ipoc_cosim.fmu.bundling import KERNEL_FILES
    from ipoc_cosim.fmu.native import SOURCE_FILES, SOURCE_FILES3

    assert "plant.py" in KERNEL_FILES
    assert "model.c" in SOURCE_FILES and not [f for f in (*SOURCE_FILES, *SOURCE_FILES3) if f.endswith(".py")]
    assert (ROOT / "fmu_src" / "c" / "plant" / "model.c").is_file()
    row = next(c for c in README.read_text(encoding="utf-8").splitlines() if c.startswith("| the plant, eq. (4)"))
    assert "every pythonfmu FMU carries it" in row and "native FMUs carry its C twin" in row


def _empty_sections(text: str) -> list[str]:
    """Section headings (``##`` and deeper; a page's title may open straight on its first section) followed, after
    blank lines, by a deeper heading with no text between: code blocks aside."""
    text = re.sub(r"```.*?```", "```", text, flags=re.S)
    lines = [ln for ln in text.splitlines() if ln.strip()]
    return [a for a, b in zip(lines, lines[1:]) if a.startswith("##") and b.startswith("#")
            and len(b) - len(b.lstrip("#")) > len(a) - len(a.lstrip("#"))]


def test_no_page_has_a_heading_with_nothing_under_it_but_subheadings():
    assert _empty_sections("## A\n\n### B\n\ntext\n") == ["## A"] and _empty_sections("## A\ntext\n### B\n") == []
    assert _empty_sections("# Title\n\n## A\ntext\n") == []
    pages = [README, *sorted((ROOT / "docs").glob("*.md"))]
    found = {p.name: _empty_sections(p.read_text(encoding="utf-8")) for p in pages}
    assert {k: v for k, v in found.items() if v} == {}
