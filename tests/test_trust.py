"""Trust (issue 16, docs/security.md): a command writes only inside its own output and never over an input; an
archive, a cache or an SSP component from elsewhere does not get in; ``validate`` tells an FMU whose declared
gains are not the ones its binary runs; exit codes and messages are what docs/errors.md says.

Every case runs through ``main()`` or the API; the file cases compare the files that must survive byte for byte
(SHA-256 before and after). The FMUs are the session's (``built_fmus``), the native ones built once here.
"""
from __future__ import annotations

import errno
import hashlib
import json
import os
import re
import shutil
import signal
import subprocess
import sys
import time
import zipfile
from pathlib import Path

import numpy as np
import pytest

from ipoc_cosim import archives
from ipoc_cosim.atomic import atomic_write, check_spares_inputs
from ipoc_cosim.cli import main
from ipoc_cosim.closed_loop import closed_loop_system
from ipoc_cosim.errors import InputError, RunError, SystemSpecError
from ipoc_cosim.fmu.bundling import guid_of_archive, write_zip

pytest_plugins = ("fmu_fixtures",)  # built_fmus, native_fmus


def digest(path: Path) -> str:
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


def tree(folder: Path) -> dict[str, str]:
    """Every file under ``folder`` → its SHA-256 (the state a command must leave as it was)."""
    return {str(p.relative_to(folder)): digest(p) for p in sorted(Path(folder).rglob("*")) if p.is_file()}


def cli(capsys, *argv: str) -> tuple[int, str, str]:
    """``main(argv)`` → (exit code, stdout, stderr); never a traceback."""
    try:
        code = main([str(a) for a in argv])
    except SystemExit as exc:  # argparse's own errors
        code = exc.code
    out, err = capsys.readouterr()
    assert "Traceback" not in err, err
    return code, out, err


def refused(capsys, *argv: str) -> str:
    """Exit code 2 and exactly one ``ipoc-cosim <cmd>: error:`` line on stderr; returns it."""
    code, _, err = cli(capsys, *argv)
    assert code == 2, (argv, code, err)
    assert err.count("\n") == 1 and err.startswith(f"ipoc-cosim {argv[0]}: error: "), err
    return err


@pytest.fixture()
def fmus(built_fmus, tmp_path):
    """Copies of the plant, LQR and Theorem 2 controller FMUs in this test's folder (no design JSON beside them)."""
    out = {}
    for key in ("plant", "lqr", "theorem2"):
        out[key] = tmp_path / Path(built_fmus[key]).name
        shutil.copyfile(built_fmus[key], out[key])
    return out


@pytest.fixture()
def system_json(fmus, tmp_path):
    return closed_loop_system(fmus["plant"], fmus["lqr"]).to_json(tmp_path / "sys.json")


@pytest.fixture()
def ssp(fmus, tmp_path):
    from ipoc_cosim.ssp import export_ssp

    return export_ssp(closed_loop_system(fmus["plant"], fmus["lqr"]), tmp_path / "s.ssp", step=1e-3, stop_time=0.1)


# ---- item 3: an output is never an input ---------------------------------------------------------------------

def test_no_command_writes_over_its_input(fmus, system_json, ssp, tmp_path, capsys):
    folder = tmp_path / "unpacked"
    with zipfile.ZipFile(ssp) as zf:
        zf.extractall(folder)
    link = tmp_path / "hardlink.json"
    os.link(system_json, link)
    odd = tmp_path / "o.partial.csv"  # an FMU named like the log a stopped run of --csv o.csv writes
    shutil.copyfile(fmus["lqr"], odd)
    before = tree(tmp_path)
    P, C = fmus["plant"], fmus["lqr"]
    cases = [
        (("export-ssp", P, C, "-o", P), f"--out {P}: is an input file ({P}), which this command reads"),
        (("export-ssp", system_json, "-o", system_json), "which this command reads"),
        (("export-ssp", ssp, "-o", ssp), "which this command reads"),
        (("simulate", system_json, "--csv", system_json), f"--csv {system_json}: is an input file"),
        (("simulate", system_json, "--npz", system_json), f"--npz {system_json}: is an input file"),
        (("simulate", system_json, "--csv", link), f"--csv {link}: is an input file ({system_json})"),
        (("simulate", ssp, "--csv", ssp), f"--csv {ssp}: is an input file"),
        (("simulate", folder, "--csv", folder / "SystemStructure.ssd"), f"is an input file (in {folder})"),
        (("simulate", P, C, "--csv", C), "is an input file"),
        (("simulate", P, odd, "--csv", tmp_path / "o.csv"), f"--csv {odd}: is an input file"),
    ]
    for argv, needle in cases:
        assert needle in refused(capsys, *argv), argv
    assert tree(tmp_path) == before


def test_plot_and_build_never_write_over_their_inputs(designs, tmp_path, capsys):
    log = tmp_path / "fig4_pendulum_angle.png"  # a log that happens to bear a figure's name
    log.write_text('"time","x_d","dx_d","phi","dphi","u"\n0,0,0,0.5,0,1\n0.1,0,0,0.4,0,1\n')
    design = tmp_path / "PdcTheorem2.json"
    designs["theorem2"].save(design)
    before = tree(tmp_path)
    assert "--out " in refused(capsys, "plot", log, "-o", tmp_path)
    assert "is a --design file" in refused(capsys, "build", "--design", design, "-o", tmp_path)
    assert tree(tmp_path) == before


def test_the_api_checks_the_same(fmus, tmp_path):
    from ipoc_cosim.cosim import simulate
    from ipoc_cosim.ssp import export_osp, export_ssp

    system = closed_loop_system(fmus["plant"], fmus["lqr"])
    before = tree(tmp_path)
    with pytest.raises(SystemSpecError, match="is the FMU of instance 'plant'"):
        export_ssp(system, fmus["plant"], step=1e-3, stop_time=1)
    with pytest.raises(SystemSpecError, match="is the FMU of instance 'controller'"):
        simulate(system, 0.1, step=1e-3, npz=fmus["lqr"])
    assert tree(tmp_path) == before
    odd = tmp_path / "OspSystemStructure.xml"  # an FMU file that bears the OSP file's name
    shutil.copyfile(fmus["plant"], odd)
    with pytest.raises(SystemSpecError, match="is the FMU of instance 'plant'"):
        export_osp(closed_loop_system(odd, fmus["lqr"]), tmp_path, step=1e-3)
    assert digest(odd) == digest(fmus["plant"])
    with pytest.raises(InputError, match="is the system file"):
        check_spares_inputs([(tmp_path / "a" / ".." / "sys.json", "--csv")],
                            [(tmp_path / "sys.json", "the system file")])


# ---- items 1, 2, 17 and the .partial folder: run writes only inside its own output ---------------------------

def test_run_refuses_a_folder_holding_files_it_did_not_write(tmp_path, capsys):
    out = tmp_path / "mine"
    (out / "fmu").mkdir(parents=True)
    (out / "fmu" / "notes.txt").write_text("my own FMU notes")
    (out / "theorem1.csv").write_text("my own data\n")
    before = tree(tmp_path)
    err = refused(capsys, "run", "-o", out, "--stop", "0.1", "--quiet")
    assert f"--out {out}: holds fmu, theorem1.csv, and it holds no earlier run" in err
    assert tree(tmp_path) == before and sorted(p.name for p in tmp_path.iterdir()) == ["mine"]


@pytest.mark.parametrize("argv, needle", [
    (("--stop", "1e9"), "a run of 1,000,000,000,000 steps of 0.001 s needs about"),
    (("--stop", "1e308"), "is more than 1e+15 steps"),
    (("--m0", "1e308"), "give T–S model entries up to inf"),
])
def test_run_refuses_before_any_design(argv, needle, tmp_path, capsys):
    assert needle in refused(capsys, "run", "-o", tmp_path / "r5", *argv)
    assert list(tmp_path.iterdir()) == []  # no r5/, no r5.partial/, no work folder: refused before any work


def test_run_deletes_only_what_an_earlier_run_recorded(designs, tmp_path):
    from ipoc_cosim.experiment import run_paper

    victim = tmp_path / "victim"
    (victim / "dir").mkdir(parents=True)
    (victim / "file").write_text("keep me")
    (victim / "dir" / "inner").write_text("keep me too")
    out = tmp_path / "handed"
    out.mkdir()
    (out / "notes.txt").write_text("the user's")
    (out / "summary.json").write_text(json.dumps({
        "designs": {"x": {"csv": str(victim / "file")}, "y": {"csv": "../victim/dir"},
                    "notes": {"csv": "notes.txt"}},
        "figures": ["../victim/file", str(victim / "dir"), "notes.txt"]}))
    kept = tree(victim) | {"notes.txt": digest(out / "notes.txt")}
    summary = run_paper(out, stop_time=0.05, designs={"lqr": designs["lqr"]}, native=False)
    assert tree(victim) | {"notes.txt": digest(out / "notes.txt")} == kept
    assert summary["designs"]["lqr"]["csv"] == "lqr.csv" and (out / "lqr.csv").is_file()
    assert json.loads((out / "summary.json").read_text())["figures"] == summary["figures"]


def test_a_second_failed_run_keeps_the_first_ones_partial_folder(designs, tmp_path, monkeypatch):
    from ipoc_cosim import experiment

    def fail(*args, **kwargs):
        raise RunError("the build failed")

    monkeypatch.setattr(experiment, "build_all", fail)
    out = tmp_path / "res"
    with pytest.raises(RunError, match=r"this run's files are in .*res\.partial/"):
        experiment.run_paper(out, stop_time=0.1, designs={"lqr": designs["lqr"]}, native=False)
    (tmp_path / "res.partial" / "lqr.partial.csv").write_text("the first run's rows\n")
    first = tree(tmp_path / "res.partial")
    with pytest.raises(RunError, match=r"this run's files are in .*res\.partial\.2/"):
        experiment.run_paper(out, stop_time=0.1, designs={"lqr": designs["lqr"]}, native=False)
    assert tree(tmp_path / "res.partial") == first and not out.exists()


# ---- items 5–7: archives, the SSP cache, components from elsewhere -------------------------------------------

def test_a_planted_file_in_the_ssp_cache_is_never_used(ssp, tmp_path):
    from ipoc_cosim.ssp import read_ssp

    cache = tmp_path / "cache"
    system = read_ssp(ssp, extract_dir=cache)
    cached = Path(system.instances[1].fmu)
    member = zipfile.ZipFile(ssp).read(f"resources/{cached.name}")
    assert cached.read_bytes() == member
    planted = bytearray(member)
    planted[len(planted) // 2] ^= 0xFF  # same size, other content (flipped gains would be the same)
    cached.write_bytes(bytes(planted))
    again = read_ssp(ssp, extract_dir=cache)
    assert Path(again.instances[1].fmu).read_bytes() == member


def test_the_default_ssp_cache_is_this_users_private_folder(ssp, tmp_path, monkeypatch):
    import tempfile

    from ipoc_cosim.ssp import read_ssp

    monkeypatch.delenv("IPOC_COSIM_SSP_CACHE", raising=False)
    monkeypatch.setattr(tempfile, "gettempdir", lambda: str(tmp_path))
    fmu = Path(read_ssp(ssp).instances[0].fmu)
    root = tmp_path / f"ipoc_cosim_ssp-{os.getuid()}"
    assert fmu.is_relative_to(root) and (root.stat().st_mode & 0o777) == 0o700
    shutil.rmtree(root)
    root.mkdir(mode=0o777)
    root.chmod(0o777)  # a folder others may write: refused, not used
    with pytest.raises(SystemSpecError, match="is not a folder of this user's that only this user may write"):
        read_ssp(ssp)


def _ssp_with_source(ssp: Path, dest: Path, source: str) -> Path:
    with zipfile.ZipFile(ssp) as zf:
        files = {n: zf.read(n) for n in zf.namelist()}
    ssd = files["SystemStructure.ssd"].decode()
    files["SystemStructure.ssd"] = re.sub(r'source="resources/[^"]*IpocPlant[^"]*"', f'source="{source}"', ssd,
                                          count=1).encode()
    assert files["SystemStructure.ssd"].decode() != ssd
    write_zip(dest, files)
    return dest


def test_components_outside_the_ssp_are_refused_unless_allowed(ssp, fmus, tmp_path, capsys):
    elsewhere = fmus["plant"].resolve()
    for source in (elsewhere.as_uri(), str(elsewhere)):
        bad = _ssp_with_source(ssp, tmp_path / "bad.ssp", source)
        err = refused(capsys, "simulate", bad, "--csv", tmp_path / "o.csv", "--quiet")
        assert f"source {source!r} is outside the SSP package" in err and "--allow-outside" in err
        assert not (tmp_path / "o.csv").exists()
    code, out, _ = cli(capsys, "simulate", bad, "--csv", tmp_path / "o.csv", "--quiet", "--allow-outside")
    assert code == 0 and out.startswith("completed")
    folder = tmp_path / "folder"  # an unpacked SSP whose FMU is a link out of it
    with zipfile.ZipFile(ssp) as zf:
        zf.extractall(folder)
    linked = next((folder / "resources").glob("IpocPlant*.fmu"))
    linked.unlink()
    linked.symlink_to(elsewhere)
    assert "is outside the SSP package" in refused(capsys, "simulate", folder, "--csv", tmp_path / "o2.csv")


def _padded(fmu: Path, dest: Path, extra: dict[str, bytes]) -> Path:
    with zipfile.ZipFile(fmu) as zf:
        files = {i.filename: zf.read(i) for i in zf.infolist() if not i.is_dir()}
    write_zip(dest, files | extra)
    return dest


def test_archive_limits_name_the_limit_and_how_to_raise_it(fmus, ssp, tmp_path, capsys, monkeypatch):
    big = _padded(fmus["plant"], tmp_path / "Big.fmu", {"resources/pad.bin": bytes(3_000_000)})
    assert big.stat().st_size < 2 * fmus["plant"].stat().st_size  # zeros: a small archive, a large expansion
    monkeypatch.setenv(archives.MAX_BYTES_ENV, "2000000")
    err = refused(capsys, "simulate", big, fmus["lqr"], "--stop", "0.01", "--csv", tmp_path / "o.csv")
    assert "the archive expands to" in err and "more than the limit of 1.9 MiB" in err
    assert f"raise the limit with {archives.MAX_BYTES_ENV}=BYTES" in err
    code, out, err = cli(capsys, "validate", big)  # fmpy's and fmutool's checks do not expand it either
    assert code == 1 and "more than the limit" in out and f"{big}: " in err and "fmutool: not run: " in out
    log = tmp_path / "big.npz"
    np.savez_compressed(log, data=np.zeros(400_000, dtype=[("time", float)]))
    assert "more than the limit of 1.9 MiB" in refused(capsys, "plot", log, "-o", tmp_path / "figs")
    monkeypatch.setenv(archives.MAX_BYTES_ENV, "4000000")
    code, _, _ = cli(capsys, "simulate", big, fmus["lqr"], "--stop", "0.01", "--csv", tmp_path / "o.csv", "--quiet")
    assert code == 0
    monkeypatch.setenv(archives.MAX_ENTRIES_ENV, "3")
    err = refused(capsys, "simulate", ssp, "--csv", tmp_path / "o.csv")
    assert "entries, more than the limit of 3" in err and archives.MAX_ENTRIES_ENV in err
    assert (archives.DEFAULT_MAX_BYTES, archives.DEFAULT_MAX_ENTRIES) == (512 * 1024**2, 10_000)


def test_a_symlink_entry_in_an_fmu_is_a_clear_error(fmus, tmp_path, capsys):
    with zipfile.ZipFile(fmus["plant"]) as zf:
        files = {i.filename: zf.read(i) for i in zf.infolist()}
    dest = tmp_path / "Linked.fmu"
    with zipfile.ZipFile(dest, "w") as zf:
        for name, data in files.items():
            zf.writestr(name, data)
        info = zipfile.ZipInfo("resources")
        info.create_system, info.external_attr = 3, (0o120777 << 16)
        zf.writestr(info, "/etc")
    err = refused(capsys, "simulate", dest, fmus["lqr"], "--csv", tmp_path / "o.csv")
    assert "entry 'resources' is a symbolic link" in err


# ---- item 9: validate tells the gains a binary runs from the ones it declares ---------------------------------

def _tamper(src: Path, dest: Path, *, guid: str = "keep", name: str = "K[1,3]") -> Path:
    """``src`` with the start of ``name`` negated in modelDescription.xml; the GUID kept, recomputed from the
    new content (as an attacker could), or replaced by another."""
    with zipfile.ZipFile(src) as zf:
        files = {i.filename: zf.read(i) for i in zf.infolist() if not i.is_dir()}
    md = files["modelDescription.xml"].decode()
    if name:
        i = md.index(f'name="{name}"')
        j = md.index('start="', i) + 7
        k = md.index('"', j)
        md = md[:j] + repr(-float(md[j:k])) + md[k:]
    old = re.search(r'guid="([^"]+)"', md).group(1)
    files["modelDescription.xml"] = md.encode()
    if guid == "recompute":
        files["modelDescription.xml"] = md.replace(old, guid_of_archive(files)).encode()
    elif guid != "keep":
        files["modelDescription.xml"] = md.replace(old, guid).encode()
    return write_zip(dest, files)


@pytest.fixture(scope="module")
def native_fmus(native_fmus, tmp_path_factory):
    """The session's native plant and Theorem 2 FMUs (tests/fmu_fixtures.py), copied without the rest: no design
    file beside them, validate must tell from the FMU alone."""
    folder = tmp_path_factory.mktemp("native")
    return {key: Path(shutil.copy2(native_fmus[key], folder)) for key in ("plant", "theorem2")}


def test_validate_passes_the_fmus_built_here_without_their_design(fmus, native_fmus, capsys):
    code, out, err = cli(capsys, "validate", "--no-fmutool", fmus["plant"], fmus["lqr"], fmus["theorem2"],
                         native_fmus["plant"], native_fmus["theorem2"])
    assert code == 0 and out.count(": ok") == 5 and err == "", out


@pytest.mark.parametrize("backend", ["pythonfmu", "native"])
def test_validate_finds_declared_gains_the_binary_does_not_run(backend, fmus, native_fmus, tmp_path, capsys):
    src = fmus["theorem2"] if backend == "pythonfmu" else native_fmus["theorem2"]
    kept = _tamper(src, tmp_path / "Kept.fmu")
    code, out, err = cli(capsys, "validate", "--no-fmutool", kept)
    assert code == 1 and "does not match the FMU's content" in out and "not run" in out
    assert f"ipoc-cosim validate: {kept}: the GUID" in err  # the problems on stderr too
    if backend == "pythonfmu":  # the GUID recomputed from the edited content: the binary's u tells
        redone = _tamper(src, tmp_path / "Redone.fmu", guid="recompute")
        code, out, _ = cli(capsys, "validate", "--no-fmutool", redone)
        assert code == 1 and "does not match" not in out
        assert re.search(r"its binary computes u = \S+ N at x = \(.*\), the PDC law of the gains its "
                         r"modelDescription declares gives \S+ N", out), out


@pytest.mark.parametrize("backend", ["pythonfmu", "native"])
@pytest.mark.parametrize("key, name", [("theorem2", "K[1,3]"), ("theorem2", "K[16,1]"), ("theorem2", "s_max[3]"),
                                       ("theorem2", "m1"), ("plant", "m0"), ("plant", "l")])
def test_behaviour_check_compares_the_binary_with_the_declaration(backend, key, name, fmus, native_fmus):
    """Both backends: a declared start value edited in memory (the archive untouched, so no GUID helps)."""
    from fmpy import read_model_description

    from ipoc_cosim.fmu.behaviour import behaviour_problems

    path = fmus[key] if backend == "pythonfmu" else native_fmus[key]
    md = read_model_description(str(path), validate=False)
    assert behaviour_problems(path, md) == []
    var = next(v for v in md.modelVariables if v.name == name)
    var.start = str(float(var.start) * 1.01)
    problems = behaviour_problems(path, md)
    assert len(problems) == 1 and ("its binary computes u" if key != "plant" else "its binary gives") in problems[0]


def test_a_changed_guid_fails_validate(fmus, tmp_path, capsys):
    other = _tamper(fmus["lqr"], tmp_path / "Guid.fmu", guid="{12345678-1234-8234-9234-123456789abc}", name="")
    code, out, _ = cli(capsys, "validate", "--no-fmutool", other)
    assert code == 1 and "the GUID {12345678-1234-8234-9234-123456789abc} does not match" in out


# ---- items 14–16, 18: exit codes and messages --------------------------------------------------------------

@pytest.mark.parametrize("x0, needle", [("0,0,2,0", "|phi| = 2 rad > pi/2 at t = 0 s"),
                                        ("0,0,1.5,0", "rad > pi/2 at t = 0.0")])
def test_divergence_is_exit_3(x0, needle, fmus, tmp_path, capsys):
    csv = tmp_path / "a.csv"
    code, out, err = cli(capsys, "simulate", fmus["plant"], fmus["theorem2"], f"--x0={x0}", "--stop", "2", "--csv", csv,
                         "--quiet")
    assert code == 3 and out.startswith("diverged: stopped after"), (code, err)
    assert err.startswith("ipoc-cosim simulate: diverged: ") and needle in err and err.count("\n") == 1
    assert "rows so far in" in err and (tmp_path / "a.partial.csv").is_file() and not csv.exists()


def test_a_new_stopped_run_leaves_no_stale_partial_of_the_other_format(fmus, tmp_path, capsys):
    csv, npz = tmp_path / "x.csv", tmp_path / "x.npz"
    args = ("simulate", fmus["plant"], fmus["theorem2"], "--x0=0,0,2,0", "--stop", "2", "--quiet", "--csv", csv)
    assert cli(capsys, *args, "--npz", npz)[0] == 3
    assert {p.name for p in tmp_path.glob("x.partial.*")} == {"x.partial.csv", "x.partial.npz"}
    assert cli(capsys, *args)[0] == 3
    assert {p.name for p in tmp_path.glob("x.partial.*")} == {"x.partial.csv"}


def _closed_stdout(*argv: str, cwd: Path) -> subprocess.CompletedProcess:
    exe = Path(sys.executable).with_name("ipoc-cosim")
    line = " ".join(f"'{a}'" for a in (exe, *argv))
    return subprocess.run(["sh", "-c", f"exec {line} >&-"], cwd=cwd, capture_output=True, text=True, timeout=120)


def test_a_closed_stdout_gives_no_traceback(fmus, tmp_path):
    runs = [(("design", "--theorem", "lqr", "-o", "d.json"), "d.json"),
            (("simulate", fmus["plant"], fmus["lqr"], "--stop", "0.05", "--csv", "s.csv", "--quiet"), "s.csv"),
            (("export-ssp", fmus["plant"], fmus["lqr"], "-o", "e.ssp"), "e.ssp")]
    for argv, written in runs:
        proc = _closed_stdout(*map(str, argv), cwd=tmp_path)
        assert proc.returncode == 0 and proc.stderr == "", (argv, proc.returncode, proc.stderr)
        assert (tmp_path / written).stat().st_size > 100
    json.loads((tmp_path / "d.json").read_text())


def _loaded(pid: int, library: str) -> bool:
    try:
        return library in Path(f"/proc/{pid}/maps").read_text()
    except OSError:
        return False


@pytest.mark.skipif(not Path("/proc/self/maps").exists(), reason="needs /proc to see when numpy is loaded")
@pytest.mark.parametrize("signum, code, said", [(signal.SIGINT, 130, r"interrupted \(Ctrl-C\)"),
                                                (signal.SIGTERM, 143, r"terminated \(SIGTERM\)")])
@pytest.mark.parametrize("delay", [0.0, 0.2])
def test_ctrl_c_in_the_first_second_is_one_line(delay, signum, code, said, tmp_path):
    """SIGINT (SIGTERM) as soon as the command's modules load (numpy's extension mapped) and a little later."""
    exe = Path(sys.executable).with_name("ipoc-cosim")
    proc = subprocess.Popen([str(exe), "design", "-o", "d.json"], cwd=tmp_path, stdout=subprocess.DEVNULL,
                            stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 30
    while not _loaded(proc.pid, "_multiarray_umath") and proc.poll() is None and time.monotonic() < deadline:
        time.sleep(0.002)
    time.sleep(delay)
    proc.send_signal(signum)
    err = proc.communicate(timeout=60)[1]
    assert proc.returncode == code and "Traceback" not in err, (proc.returncode, err)
    assert re.fullmatch(rf"ipoc-cosim( design)?: {said}\n", err), err
    assert not (tmp_path / "d.json").exists()


@pytest.mark.parametrize("argv, needle", [
    (("design", "--l", "1e308"), "give T–S model entries up to 1.04e+308 (at most 1e+60)"),
    (("design", "--g", "1e200"), "give T–S model entries up to"),
    (("design", "--m0", "1e308"), "give T–S model entries up to inf"),
])
def test_inputs_that_broke_the_solver_are_input_errors(argv, needle, tmp_path, capsys):
    assert needle in refused(capsys, *argv, "-o", tmp_path / "d.json")
    assert not (tmp_path / "d.json").exists()


def test_horizons_too_long_are_short_input_errors(fmus, tmp_path, capsys):
    for argv in (("--stop", "1e308"), ("--step", "1e-300")):
        err = refused(capsys, "simulate", fmus["plant"], fmus["lqr"], *argv, "--csv", tmp_path / "o.csv")
        assert "is more than 1e+15 steps" in err and len(err) < 200, err
    assert list(tmp_path.glob("o*")) == []


def test_deeply_nested_json_is_an_input_error(fmus, tmp_path, capsys):
    deep = tmp_path / "deep.json"
    deep.write_text("[" * 100_000 + "]" * 100_000)
    assert "nested too deeply" in refused(capsys, "build", "--design", deep, "-o", tmp_path / "b")
    assert "nested too deeply" in refused(capsys, "simulate", deep, "--csv", tmp_path / "o.csv")
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted(["deep.json", *(p.name for p in fmus.values())])


def test_api_calls_with_wrong_arguments_are_input_errors(designs, tmp_path):
    from ipoc_cosim import build_all, theorem1, theorem2
    from ipoc_cosim.cosim import count_steps
    from ipoc_cosim.experiment import run_paper
    from ipoc_cosim.paper import PAPER
    from ipoc_cosim.reference import sampled

    with pytest.raises(InputError, match="designs must be a mapping name -> Design"):
        build_all(tmp_path / "b", [designs["lqr"]], x0=PAPER.x0)
    for f in (theorem1, theorem2):
        with pytest.raises(InputError, match="model must be a TSModel"):
            f(None)
    with pytest.raises(InputError, match=r"a reference of 1,000,000,000,000 steps of 0.001 s needs about"):
        sampled(PAPER.params, designs["lqr"], PAPER.x0, 1e9, 1e-3)
    with pytest.raises(InputError, match=r"is more than 1e\+15 steps"):
        count_steps(0.0, 1e308, 1e-3)  # the master's check, before any FMU is opened (simulate, Master.run)
    with pytest.raises(InputError, match=r"is more than 1e\+15 steps"):
        run_paper(tmp_path / "r", stop_time=1e308)
    assert list(tmp_path.iterdir()) == []


def test_a_folder_given_for_a_file_says_so(fmus, tmp_path, capsys):
    assert f"{tmp_path} is a folder" in refused(capsys, "simulate", tmp_path, fmus["lqr"], "--csv", tmp_path / "o.csv")
    assert f"{tmp_path} is a folder, expected a CSV" in refused(capsys, "plot", tmp_path, "-o", tmp_path / "p")
    assert f"{tmp_path} is a folder, expected a design JSON" in refused(capsys, "build", "--design", tmp_path,
                                                                      "-o", tmp_path / "b")


def test_a_full_disk_names_the_file(tmp_path, capsys, monkeypatch):
    import ipoc_cosim.atomic as atomic

    def full(fd):
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))

    monkeypatch.setattr(atomic.os, "fsync", full)
    with pytest.raises(OSError, match=re.escape(f"No space left on device: '{tmp_path / 'a.txt'}'")):
        atomic_write(tmp_path / "a.txt", lambda handle: handle.write(b"x"))
    code, _, err = cli(capsys, "design", "--theorem", "lqr", "-o", tmp_path / "d.json")
    assert code == 1 and f"No space left on device: '{tmp_path / 'd.json'}'" in err
    assert list(tmp_path.iterdir()) == []  # no temp file left either
    log = tmp_path / "run.csv"
    log.write_text('"time","x_d","dx_d","phi","dphi","u"\n0,0,0,0.5,0,1\n0.1,0,0,0.4,0,1\n')
    code, _, err = cli(capsys, "plot", log, "-o", tmp_path / "figs")
    assert code == 1 and f"No space left on device: '{tmp_path / 'figs' / 'fig2_cart_position.png'}'" in err
    assert list((tmp_path / "figs").iterdir()) == []


def test_plot_refuses_a_log_with_no_finite_value(tmp_path, capsys):
    log = tmp_path / "nan.csv"
    log.write_text('"time","x_d","dx_d","phi","dphi","u"\n' + "".join(f"{t},nan,nan,nan,nan,nan\n" for t in (0, 1)))
    err = refused(capsys, "plot", log, "-o", tmp_path / "figs")
    assert "holds no finite value (only NaN or inf) in the columns x_d, dx_d, phi, dphi, u" in err
    assert not (tmp_path / "figs").exists()


def test_export_ssp_refuses_a_value_the_fmu_rejects(fmus, tmp_path, capsys):
    out = tmp_path / "m.ssp"
    err = refused(capsys, "export-ssp", fmus["plant"], fmus["lqr"], "--set", "plant.m0=-1", "-o", out)
    assert "the start values given are refused by the FMUs" in err and "m0 must be > 0 kg" in err
    assert not out.exists()
    code, _, _ = cli(capsys, "export-ssp", fmus["plant"], fmus["lqr"], "--set", "plant.m0=2", "-o", out)
    assert code == 0 and out.is_file()


def test_the_behaviour_probe_states_cover_every_rule(designs):
    """The states validate probes at give every one of the 16 rules a weight (so any K row that differs shows)."""
    from ipoc_cosim.fmu.behaviour import PROBE_STATES
    from ipoc_cosim.pdc import pdc_scalar

    d = designs["theorem2"]
    phi_max, dphi_max = 1.0472, 6.0
    weights = np.array([pdc_scalar(d.K.tolist(), d.bounds.tolist(), d.params.m0, d.params.m1,
                                   a, b, c * phi_max, e * dphi_max)[1] for a, b, c, e in PROBE_STATES])
    assert np.all(weights.max(axis=0) > 1e-3)


def test_security_doc_quotes_the_code():
    """docs/security.md's numbers are the code's constants."""
    from ipoc_cosim.cosim.master import MAX_STEPS
    from ipoc_cosim.fmu import behaviour
    from ipoc_cosim.ts_model import MAX_ENTRY

    text = (Path(__file__).parents[1] / "docs" / "security.md").read_text(encoding="utf-8")
    assert f"at most {archives.DEFAULT_MAX_BYTES // 1024**2} MiB" in text
    assert f"at most {archives.DEFAULT_MAX_ENTRIES:,} entries" in text
    assert archives.MAX_BYTES_ENV in text and archives.MAX_ENTRIES_ENV in text
    assert f"u at {len(behaviour.PROBE_STATES)} states" in text
    assert behaviour.PROBE_RTOL == 1e-9 and "within a relative 1e-9" in text
    assert MAX_STEPS == 10**15 and "more than 10¹⁵ steps" in text
    assert MAX_ENTRY == 1e60 and "beyond\n  10⁶⁰" in text
    h, force = behaviour.PLANT_PROBE
    assert f"one {h * 1e3:g} ms step with u = {force:g} N" in text


@pytest.mark.parametrize("path", ["", "   "])
def test_an_empty_output_path_is_refused_by_name(path, tmp_path):
    from ipoc_cosim.atomic import check_output_dir, check_output_file
    from ipoc_cosim.errors import InputError

    for check, what in ((check_output_file, "--csv"), (check_output_dir, "--out")):
        with pytest.raises(InputError, match=rf"^{what}: empty path$"):
            check(path, what)
    assert check_output_file(tmp_path / "a.csv", "--csv") == tmp_path / "a.csv"
    assert check_output_dir(tmp_path / "new", "--out") == tmp_path / "new" and not (tmp_path / "new").exists()
