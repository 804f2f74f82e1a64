"""``ipoc-cosim validate`` refuses a controller FMU whose baked gains, bounds, Q or claims contradict the design
JSON beside it (issue 11 item 7, FMU side: ``fmu.validate.baked_gains_problems`` calls
``certify.check_baked_gains``), for the pythonfmu and the native FMUs. The tampered FMUs are copies whose
modelDescription start values were edited; everything else in them is as built."""
from __future__ import annotations

import re
import shutil
import zipfile
from pathlib import Path

import pytest

from ipoc_cosim.cli import main
from ipoc_cosim.fmu.build import build_all, build_controller_fmu
from ipoc_cosim.fmu.validate import validate_fmu
from ipoc_cosim.paper import PAPER

pytestmark = pytest.mark.slow  # builds FMUs
pytest_plugins = ("fmu_fixtures",)  # built_fmus (the pythonfmu FMUs), native_fmus

HAVE_CC = shutil.which("cc") is not None or shutil.which("gcc") is not None
BACKENDS = ["pythonfmu", pytest.param("native", marks=pytest.mark.skipif(not HAVE_CC, reason="no C compiler"))]


@pytest.fixture
def fmus(request):
    return request.getfixturevalue("built_fmus" if request.param == "pythonfmu" else "native_fmus")


def _set_start(text: str, name: str, value: str) -> str:
    pattern = rf'(<ScalarVariable name="{re.escape(name)}"[^>]*>\s*<\w+[^>]*?start=")([^"]*)(")'
    new, n = re.subn(pattern, rf"\g<1>{value}\g<3>", text)
    assert n == 1, name
    return new


def _tampered(src: Path, dest_dir: Path, starts: dict[str, str], with_json: bool = True) -> Path:
    """A copy of controller FMU ``src`` (and its design JSON) in ``dest_dir`` with the given start values."""
    dest_dir.mkdir(parents=True, exist_ok=True)
    dest = dest_dir / src.name
    with zipfile.ZipFile(src) as zin, zipfile.ZipFile(dest, "w", zipfile.ZIP_DEFLATED) as zout:
        for info in zin.infolist():
            data = zin.read(info.filename)
            if info.filename == "modelDescription.xml":
                text = data.decode("utf-8")
                for name, value in starts.items():
                    text = _set_start(text, name, value)
                data = text.encode("utf-8")
            zout.writestr(info, data)
    if with_json:
        shutil.copy2(src.with_suffix(".json"), dest.with_suffix(".json"))
    return dest


def _start(fmu: Path, name: str) -> str:
    text = zipfile.ZipFile(fmu).read("modelDescription.xml").decode("utf-8")
    m = re.search(rf'<ScalarVariable name="{re.escape(name)}"[^>]*>\s*<\w+[^>]*?start="([^"]*)"', text)
    assert m, name
    return m.group(1)


@pytest.mark.parametrize("fmus", BACKENDS, indirect=True)
def test_untampered_fmus_validate_clean_with_their_design(fmus):
    for key in ("theorem1", "theorem2", "lqr"):
        assert fmus[key].with_suffix(".json").is_file()
        assert validate_fmu(fmus[key]) == [], key
    assert validate_fmu(fmus["plant"]) == []


@pytest.mark.parametrize("fmus", BACKENDS, indirect=True)
def test_tampered_gain_is_refused(fmus, tmp_path, capsys):
    src = fmus["theorem2"]
    k11 = float(_start(src, "K[1,1]"))
    bad = _tampered(src, tmp_path / "k", {"K[1,1]": repr(1.5 * k11)})
    problems = validate_fmu(bad)
    # the design's own findings, then the FMU's: its GUID is not its content's, so its binary is not run
    content = [p for p in problems if not p.startswith("PdcTheorem2.json: ")]
    assert len(content) == 2 and "does not match the FMU's content" in content[0] and content[1].startswith(
        "not run"), problems
    (line,) = [p for p in problems if "baked K differs from the design's (largest difference " in p]
    assert float(line.rsplit(" ", 1)[1].rstrip(")")) == pytest.approx(abs(0.5 * k11), rel=1e-3)
    # the same FMU without the design beside it: the GUID still tells (tests/test_trust.py: and the binary)
    alone = _tampered(src, tmp_path / "alone", {"K[1,1]": repr(1.5 * k11)}, with_json=False)
    assert validate_fmu(alone) == content
    # the CLI refuses it, naming the design file and the gain
    code = main(["validate", "--no-fmutool", str(bad)])
    out = capsys.readouterr().out
    assert code == 1 and f"{bad}: {len(problems)} problem(s)" in out and "baked K differs" in out


@pytest.mark.parametrize("fmus", BACKENDS, indirect=True)
def test_flipped_gains_fail_the_certificate(fmus, tmp_path):
    src = fmus["lqr"]
    flips = {f"K[{r},{c}]": repr(-float(_start(src, f"K[{r},{c}]"))) for r in range(1, 17) for c in range(1, 5)}
    problems = validate_fmu(_tampered(src, tmp_path, flips))
    assert any("the certificate does not hold for these gains" in p for p in problems), problems


@pytest.mark.parametrize("fmus", BACKENDS, indirect=True)
@pytest.mark.parametrize("name, value, needle", [
    ("alpha", "5.0", "the FMU states alpha = 5, the design has 0.9"),
    ("theorem", "theorem1", "the FMU states theorem = 'theorem1', the design has 'theorem2'"),
    ("s_max[1]", "0.5", "baked bounds differs from the design's"),
    ("Q[2,2]", "1e3", "baked Q"),
])
def test_tampered_claims_bounds_and_q_are_refused(fmus, tmp_path, name, value, needle):
    problems = validate_fmu(_tampered(fmus["theorem2"], tmp_path, {name: value}))
    assert any(needle in p for p in problems), problems


@pytest.mark.parametrize("fmus", BACKENDS, indirect=True)
def test_another_designs_json_beside_the_fmu_is_refused(fmus, tmp_path):
    """The JSON of theorem1 beside PdcTheorem2.fmu (e.g. a stale file): the gains are not that design's."""
    dest = _tampered(fmus["theorem2"], tmp_path, {}, with_json=False)
    shutil.copy2(fmus["theorem1"].with_suffix(".json"), dest.with_suffix(".json"))
    problems = validate_fmu(dest)
    assert any("baked K differs" in p for p in problems) and any("theorem" in p for p in problems), problems
    (tmp_path / "PdcTheorem2.json").write_text("{not json")
    (line,) = validate_fmu(dest)
    assert line.startswith("PdcTheorem2.json (the design beside the FMU) cannot be loaded: ")


def test_a_build_is_not_judged_by_a_stale_json(designs, tmp_path):
    """The builder validates against the interface of the design it builds; a stale JSON in the folder (here
    theorem1's under theorem2's FMU name) does not fail the build."""
    shutil.copy2(Path(build_all(tmp_path / "t1", {"theorem1": designs["theorem1"]}, crosscheck=False,
                                x0=PAPER.x0)["theorem1"])
                 .with_suffix(".json"), tmp_path / "PdcTheorem2.json")
    path = build_controller_fmu(designs["theorem2"], tmp_path)
    assert path.name == "PdcTheorem2.fmu"
    assert validate_fmu(path)  # as found, beside the wrong design: refused


def _rezip(src: Path, dest: Path, replace: dict[str, bytes]) -> Path:
    with zipfile.ZipFile(src) as zin, zipfile.ZipFile(dest, "w", zipfile.ZIP_DEFLATED) as zout:
        for info in zin.infolist():
            zout.writestr(info, replace.get(info.filename, zin.read(info.filename)))
    shutil.copy2(src.with_suffix(".json"), dest.with_suffix(".json"))
    return dest


def _pythonfmu_with_other_gain(src: Path, dest: Path, old: float, new: float, rename: bool = True) -> Path:
    """The slave module's baked K[1,1] (its CONFIG) changed, and (``rename``) the module renamed by the hash of
    its new content, as the builder names it; the modelDescription left as built."""
    import hashlib

    with zipfile.ZipFile(src) as zf:
        module = zf.read("resources/slavemodule.txt").decode().strip()
        script = zf.read(f"resources/{module}.py").decode("utf-8")
        names = zf.namelist()
    needle = f'["K[1,1]", "Real", "parameter", "tunable", "exact", {old!r},'
    assert script.count(needle) == 1
    data = script.replace(needle, needle.replace(repr(old), repr(new))).encode("utf-8")
    new_module = f"_fmu_pdctheorem2_{hashlib.sha256(data).hexdigest()[:8]}" if rename else module
    dest.parent.mkdir(parents=True, exist_ok=True)
    with zipfile.ZipFile(src) as zin, zipfile.ZipFile(dest, "w", zipfile.ZIP_DEFLATED) as zout:
        for name in names:
            if name == f"resources/{module}.py":
                zout.writestr(f"resources/{new_module}.py", data)
            elif name == "resources/slavemodule.txt":
                zout.writestr(name, new_module + "\n")
            else:
                zout.writestr(zin.getinfo(name), zin.read(name))
    shutil.copy2(src.with_suffix(".json"), dest.with_suffix(".json"))
    return dest


def test_a_pythonfmu_slave_module_edited_in_place_is_refused(built_fmus, tmp_path):
    """pythonfmu imports a slave module once per process by its name: one whose content no longer matches the
    hash in its name is refused (a later FMU of the same name would silently run the earlier code)."""
    src = built_fmus["theorem2"]
    old = float(_start(src, "K[1,1]"))
    bad = _pythonfmu_with_other_gain(src, tmp_path / src.name, old, 2 * old, rename=False)
    problems = validate_fmu(bad)
    assert any(p.startswith("the slave module _fmu_pdctheorem2_") and p.endswith(
        "does not match the hash of its content") for p in problems), problems


def _native_with_other_gain(src: Path, dest: Path, old: float, new: float, work: Path) -> Path:
    """The binary rebuilt from sources whose config.h bakes another K[1,1]; modelDescription and sources/ left
    as built."""
    import fmpy
    from fmpy import extract

    from ipoc_cosim.fmu.native import build_binary

    unzipdir = Path(extract(str(src), unzipdir=str(work / "fmu")))
    config = (unzipdir / "sources" / "config.h").read_text()
    assert config.count(float(old).hex()) == 1
    (unzipdir / "sources" / "config.h").write_text(config.replace(float(old).hex(), float(new).hex()))
    shutil.rmtree(unzipdir / "binaries")  # else CMake's install finds the extracted binary "up-to-date"
    binary = build_binary(unzipdir, work / "build", "PdcTheorem2")
    assert binary.read_bytes() != zipfile.ZipFile(src).read(binary.relative_to(unzipdir).as_posix())
    return _rezip(src, dest, {f"binaries/{fmpy.platform}/PdcTheorem2{fmpy.sharedLibraryExtension}":
                              binary.read_bytes()})


@pytest.mark.parametrize("fmus", BACKENDS, indirect=True)
def test_gains_changed_inside_the_fmu_are_refused(fmus, tmp_path, request):
    """The modelDescription as built, but the values an instance holds are not (the pythonfmu slave's CONFIG,
    the native binary's config.h): validate instantiates the FMU and compares."""
    src = fmus["theorem2"]
    old = float(_start(src, "K[1,1]"))
    dest = tmp_path / "out" / src.name
    dest.parent.mkdir()
    if "pythonfmu" in request.node.callspec.id:
        bad = _pythonfmu_with_other_gain(src, dest, old, 2 * old)
    else:
        bad = _native_with_other_gain(src, dest, old, 2 * old, tmp_path)
    problems = validate_fmu(bad)
    assert problems[0] == (f"PdcTheorem2.json: an instance holds 1 value(s) other than the modelDescription's "
                           f"start values, e.g. K[1,1] = {2 * old!r} (start {old!r})"), problems
    assert any(p.startswith("PdcTheorem2.json: as instantiated: baked K differs from the design's") for p in problems)
