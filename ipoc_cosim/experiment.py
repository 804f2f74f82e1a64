"""The main job: design Theorem 1, Theorem 2 and the LQR baseline for the paper's case, build the FMUs,
co-simulate each controller FMU with the plant FMU, compare with the sampled-data reference, and write
CSV logs, ``summary.json`` and figures 2–6.

The paper's case (plant, x0, designs, reported numbers) is :mod:`ipoc_cosim.paper`; the wiring of each closed
loop is :mod:`ipoc_cosim.closed_loop` (the master knows only FMI). This module only runs the job.

The pythonfmu FMUs are the run's FMUs (CSV logs, figures, metrics). The native (C) FMUs of the same designs
are built too (``fmu/native/``) and co-simulated the same way; the summary reports the largest difference
between the two backends' logs per design. Without a C compiler (or cmake) the native part is skipped and
the summary says why (docs/backends.md).
"""
from __future__ import annotations

import json
import os
import shutil
import tempfile
import time
from pathlib import Path
from typing import Any, Callable, Mapping

import numpy as np

from . import reference
from .atomic import atomic_write_text, check_output_dir
from .checks import finite, finite_or_none, fits_memory, positive
from .closed_loop import PLANT, Diverged, assess, closed_loop_system, diverged_stop, judge_log, trajectory_columns
from .cosim import count_steps, simulate
from .cosim.system import DEFAULT_ALGORITHM, check_algorithm
from .design import Design
from .errors import FmuBuildError, InputError, RunError
from .fmu.build import FMI3_SUBDIR, NATIVE_SUBDIR, build_all, native_unavailable
from .judge import check_substeps
from .metrics import metrics
from .paper import PAPER, REPORTED, paper_model, run_designs, whose
from .params import STATE_NAMES, Params
from .plant import DEFAULT_H_MAX
from .plots import plot_runs

__all__ = ["check_horizon", "check_run_folder", "compare", "format_table", "previous_run", "run_files", "run_paper"]


def compare(cols: Mapping[str, np.ndarray], ref: reference.Trajectory) -> dict[str, float]:
    """Largest |FMU − reference| per state and for u over the common time grid ('states': the largest of the four)."""
    if len(cols["time"]) != len(ref.t) or np.max(np.abs(cols["time"] - ref.t)) > 1e-9:
        raise InputError("the co-simulation and reference time grids differ")
    dev = {n: float(np.max(np.abs(cols[n] - ref.x[:, i]))) for i, n in enumerate(STATE_NAMES)}
    dev["u"] = float(np.max(np.abs(cols["u"] - ref.u)))
    dev["states"] = max(dev[n] for n in STATE_NAMES)
    return dev


def backend_difference(a: np.ndarray, b: np.ndarray) -> dict[str, Any]:
    """Largest |a − b| over two master logs (structured arrays) of one system run by two backends: per logged
    column, over all of them ("max"), and whether the logs are bit-identical. InputError if the logs do not
    have the same columns and rows."""
    if a.dtype.names != b.dtype.names or a.shape != b.shape:
        raise InputError("the two backends' logs have different columns or lengths")
    per = {n: float(np.max(np.abs(a[n].astype(float) - b[n].astype(float)), initial=0.0))
           for n in a.dtype.names if n != "time"}
    return {"max": max(per.values(), default=0.0), "columns": per, "bit_identical": a.tobytes() == b.tobytes()}


def check_horizon(stop_time: float, step: float) -> int:
    """The master's check of a run from t = 0: step finite > 0, stop finite, a whole number of steps.

    Returns the number of macro steps; raises InputError (one line) otherwise.
    """
    stop_time = finite(stop_time, "stop_time", "s")
    return count_steps(0.0, stop_time, positive(step, "step", "s"))


def run_paper(out_dir: "str | Path" = "results", variant: str = "exact", stop_time: float = 20.0,
              step: float = 1e-3, algorithm: str = DEFAULT_ALGORITHM, params: Params | None = None,
              designs: Mapping[str, Design] | None = None, progress: bool | None = None,
              report: Callable[[str], None] | None = None, native: bool = True, fmi: int = 2) -> dict[str, Any]:
    """Run the paper's experiment end to end; returns the summary written to ``out_dir/summary.json``.

    ``native``: also build the native FMUs and co-simulate them (skipped, with the reason in the summary's
    ``native`` entry, when they cannot be built here); ``fmi``: their FMI version, 2 or 3 (FMI 3.0 FMUs in
    ``fmu/native/fmi3/``; the summary's ``native.fmi_version`` says which).

    The algorithm, the horizon (:func:`check_horizon`) and ``out_dir`` are checked before any design work.
    The run writes into a temporary folder beside ``out_dir`` and moves its files in only when it has
    finished, so ``out_dir`` always holds one run's results: a failed or interrupted run leaves it as it was
    and its own files (partial logs ``<design>.partial.csv``) in ``<out_dir>.partial/``, which the error
    message names. ``report`` gets one line per phase (design, build, each co-simulation, figures).
    """
    check_algorithm(algorithm, "algorithm", error=InputError)
    if fmi not in (2, 3):
        raise InputError(f"fmi must be 2 or 3, got {fmi!r}")
    if designs is not None and not isinstance(designs, Mapping):
        raise InputError(f"designs must be a mapping name -> Design, got {type(designs).__name__}")
    n_steps = check_horizon(stop_time, step)
    check_substeps(step, DEFAULT_H_MAX, "step")  # the plant FMUs would refuse it after the designs and builds
    # the log of each co-simulation (>= 10 columns of 8 bytes) and its references, before any design work
    fits_memory(8 * 10 * 2 * (n_steps + 1), f"a run of {n_steps:,} steps of {step:g} s needs",
                "shorten the horizon (stop_time, --stop) or lengthen the step (step, --step)")
    if designs is None:
        paper_model(variant, params)  # the plant parameters can make a model at all (--m0 1e308), before any work
    out = check_output_dir(out_dir, "out_dir")
    check_run_folder(out, list(designs) if designs is not None else list(PAPER_DESIGN_NAMES))
    parent = out.parent if str(out.parent) else Path(".")
    parent.mkdir(parents=True, exist_ok=True)
    work = Path(tempfile.mkdtemp(prefix=f".{out.name}.run-", dir=parent))
    try:
        summary = _run_into(work, variant, stop_time, step, algorithm, params, designs, progress,
                            report or (lambda line: None), native, fmi)
        _move_in(work, out)
    except BaseException as exc:
        partial = _free_partial(parent, out.name)
        try:
            os.replace(work, partial)
            where = f"this run's files are in {partial}/"
        except OSError:
            shutil.rmtree(work, ignore_errors=True)
            where = "this run's files were removed"
        first = str(exc.args[0]) if exc.args else ""
        if not first and isinstance(exc, KeyboardInterrupt):
            from .signals import describe, signal_of
            first = describe(signal_of(exc))
        if isinstance(first, str) and (first or isinstance(exc, Exception)):
            note = f"{out}/ left as it was" if out.exists() else f"{out}/ not created"
            exc.args = (f"{first.replace(str(work), str(partial))}; {note}, {where}",) + tuple(exc.args[1:])
        raise
    return summary


#: The designs :func:`run_paper` runs when given none (:func:`ipoc_cosim.paper.run_designs`' keys).
PAPER_DESIGN_NAMES = ("theorem1", "theorem2", "lqr", "certified", "fuzzy")
SUMMARY = "summary.json"


def run_files(design_names: "list[str]") -> set[str]:
    """The names a run of these designs writes into its folder: summary.json, ``<design>.csv``, the figures,
    ``fmu/``."""
    from .plots import FIGURES

    return {SUMMARY, "fmu"} | {f"{n}.csv" for n in design_names} | {fname for fname, *_ in FIGURES}


def _plain(name: object) -> bool:
    """A bare file name inside the folder: no separator, not '.' or '..', not absolute, not hidden."""
    return (isinstance(name, str) and bool(name) and name == Path(name).name and "\\" not in name
            and not name.startswith(".") and "\0" not in name)


def previous_run(out: Path) -> set[str] | None:
    """The names an earlier run recorded in ``out/summary.json`` that are a run's to replace (bare names of
    the kinds a run writes: a design's CSV, a figure, ``fmu``, summary.json; anything else it lists is
    ignored, never followed), or None when ``out`` holds no run (no summary.json, or not a run's)."""
    path = out / SUMMARY
    try:  # a regular file of a sane size only (not a FIFO that would block, not a link out)
        if path.is_symlink() or not path.is_file() or path.stat().st_size > 64 * 1024**2:
            return None
        prev = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError, RecursionError):
        return None
    if not isinstance(prev, dict) or not isinstance(prev.get("designs"), dict) or not isinstance(
            prev.get("figures"), list):
        return None
    keys = [k for k, d in prev["designs"].items() if _plain(f"{k}.csv") and isinstance(d, dict)
            and d.get("csv") == f"{k}.csv"]
    allowed = run_files(keys)
    figures = {f for f in prev["figures"] if isinstance(f, str)}
    return {n for n in {f"{k}.csv" for k in keys} | figures | {"fmu", SUMMARY} if _plain(n) and n in allowed}


def check_run_folder(out: "str | Path", design_names: "list[str]", what: str = "out_dir") -> None:
    """InputError (before any work) if the folder ``out`` holds files a run of these designs would write that no
    earlier run there recorded: a folder that is not a run's keeps what is its own. ``what`` names the option in
    the message (``--out``)."""
    out = Path(out)
    if not out.is_dir():
        return
    names = run_files(design_names)
    mine = previous_run(out)
    theirs = sorted(n for n in names - (mine or set()) if (out / n).exists() or (out / n).is_symlink())
    if theirs:
        them = "it" if len(theirs) == 1 else "them"
        why = "it holds no earlier run (no run's summary.json)" if mine is None else \
            f"the earlier run's summary.json does not list {them}"
        raise InputError(f"{what} {out}: holds {', '.join(theirs)}, and {why}; a run never replaces files it "
                         f"did not write: choose a new or empty folder, or move {them} away")


def _free_partial(parent: Path, name: str) -> Path:
    """``<name>.partial`` beside the output, or ``<name>.partial.2``, ... if an earlier stopped run's is there
    (its files are never replaced)."""
    partial, k = parent / f"{name}.partial", 1
    while partial.exists() or partial.is_symlink():
        k += 1
        partial = parent / f"{name}.partial.{k}"
    return partial


def _remove(target: Path) -> None:
    """Remove a file, a symlink (not what it points to) or a real folder inside the run's folder."""
    if target.is_symlink() or not target.is_dir():
        target.unlink(missing_ok=True)
    else:
        shutil.rmtree(target)


def _move_in(work: Path, out: Path) -> None:
    """Replace ``out``'s previous run (the names :func:`previous_run` accepts) by the finished run in ``work``;
    other files in ``out`` are left alone, and a file the run would write that is not the previous run's (it
    appeared while the run ran) stops the move: RunError, ``work`` kept. summary.json goes first (out) and last
    (in)."""
    if not out.exists():
        os.replace(work, out)
        return
    old = previous_run(out) or set()
    new = {p.name for p in work.iterdir()}
    theirs = sorted(n for n in new - old if (out / n).exists() or (out / n).is_symlink())
    if theirs:
        verb = "is" if len(theirs) == 1 else "are"
        raise RunError(f"{out}: {', '.join(theirs)} appeared while the run ran and {verb} not an earlier run's; "
                       f"nothing replaced")
    _remove(out / SUMMARY)
    for name in sorted((old | new) - {SUMMARY}):
        target = out / name
        if name in old:
            _remove(target)
        if name in new:
            os.replace(work / name, target)
    os.replace(work / SUMMARY, out / SUMMARY)
    shutil.rmtree(work, ignore_errors=True)


def _run_into(out: Path, variant: str, stop_time: float, step: float, algorithm: str, params: Params | None,
              designs: Mapping[str, Design] | None, progress: bool | None,
              report: Callable[[str], None], native: bool = True, fmi: int = 2) -> dict[str, Any]:
    t0 = time.perf_counter()
    if designs is None:
        report("run: designing theorem1, theorem2 (LMIs), the LQR baseline and the certified and fuzzy designs ...")
    designs = dict(designs) if designs is not None else run_designs(variant, params=params)
    t_design = time.perf_counter() - t0
    report(f"run: designs done in {t_design:.1f} s; building {len(designs) + 1} FMUs ...")
    plant_params = params or PAPER.params
    case = {"params": plant_params, "x0": PAPER.x0, "whose": whose(plant_params)}  # the plant FMU's start values
    fmus = build_all(out / "fmu", designs, **case)
    t_build = time.perf_counter() - t0 - t_design
    report(f"run: FMUs built in {t_build:.1f} s")
    native_fmus, native_info = _build_native(out / "fmu", designs, case, native, report, fmi)
    runs: dict[str, dict[str, np.ndarray]] = {}
    summary: dict[str, Any] = {"variant": variant, "g": plant_params.g, "stop_time": stop_time, "step": step,
                               "algorithm": algorithm, "x0": list(PAPER.x0), "designs": {}}
    for k, (name, design) in enumerate(designs.items(), start=1):
        report(f"run: co-simulating {name} ({k}/{len(designs)}, {count_steps(0.0, stop_time, step):,} steps) ...")
        system = closed_loop_system(fmus["plant"], fmus[name])  # x0: the plant FMU's start values
        try:
            result = simulate(system, stop_time=stop_time, step=step, algorithm=algorithm,
                              log_inputs=(f"{PLANT}.u",), csv=out / f"{name}.csv", progress=progress,
                              progress_label=f"co-simulation {name}")
        except BaseException as exc:
            diverged = diverged_stop(exc)
            if diverged is not None:
                raise Diverged(f"design {name}: {diverged}", diverged.result) from exc
            if exc.args and isinstance(exc.args[0], str):
                exc.args = (f"design {name}: {exc.args[0]}",) + tuple(exc.args[1:])
            raise
        result = assess(result)
        native_run = _cosim_native(native_fmus, name, result.data, stop_time, step, algorithm, progress, report,
                                   out)
        cols = trajectory_columns(result.data)
        runs[name] = cols
        report(f"run: {name} {result.status}; reference solutions ...")
        refs = {"sampled_rk4": reference.sampled(plant_params, design, PAPER.x0, stop_time, step, semantics=algorithm),
                "sampled_solve_ivp": reference.sampled(plant_params, design, PAPER.x0, stop_time, step,
                                                       semantics=algorithm, integrator="solve_ivp"),
                "continuous": reference.continuous(plant_params, design, PAPER.x0, stop_time, dt_out=step)}
        m = metrics(cols["time"], np.column_stack([cols[n] for n in STATE_NAMES]), cols["u"])
        phi_ext, dphi_ext, inside = design.level_set_extent(PAPER.x0)
        summary["designs"][name] = {
            "theorem": design.theorem, "alpha": design.alpha, "lambda": design.lam,
            "status": result.status, "status_message": result.message,
            "level_set_through_x0": {"phi_max": phi_ext, "dphi_max": dphi_ext, "inside_box": inside},
            "certificate_min_margin": design.certificate.min_margin,
            "metrics": {k: (finite_or_none(v) if isinstance(v, float) else v) for k, v in m.as_dict().items()},
            "paper_reported": REPORTED.get(name),
            "max_deviation_from_reference": {k: compare(cols, r) for k, r in refs.items()},
            "left_box": judge_log(result.data).left_box,  # the controller's in_box went false (the judge's rule 3)
            # the controller's in_region output: the state stayed in the design's certified set (x0 included)
            "in_certified_set_throughout": bool(np.all(cols["in_region"] > 0.5)) if "in_region" in cols else None,
            "csv": f"{name}.csv", "fmu": str(Path(fmus[name]).relative_to(out)),
            "cosim_wall_time": result.wall_time, "macro_steps": result.steps,
            "native": native_run,
        }
    report("run: figures ...")
    figures = plot_runs(runs, out, title_suffix=f" ({variant} T–S model, g = {plant_params.g:g} m/s²)")
    summary["figures"] = [p.name for p in figures]
    if native_info["status"] == "completed":
        native_info["max_difference_vs_pythonfmu"] = max(d["native"]["max_difference_vs_pythonfmu"]
                                                         for d in summary["designs"].values())
    summary["native"] = native_info
    summary["times"] = {"design": t_design, "build": t_build, "build_native": native_info.pop("build_time", 0.0),
                        "total": time.perf_counter() - t0}
    atomic_write_text(out / "summary.json", json.dumps(summary, indent=1))
    return summary


def _build_native(dest: Path, designs: Mapping[str, Design], case: Mapping[str, Any], wanted: bool,
                  report: Callable[[str], None], fmi: int = 2) -> tuple[dict[str, Path] | None, dict[str, Any]]:
    """The native FMUs of ``designs`` in ``dest/native/`` (the plant's ``case``: build_all's params, x0, whose)
    and the summary's ``native`` entry; (None, skipped with the reason) when not wanted or they cannot be built
    here."""
    why = "not asked for (native=False)" if not wanted else native_unavailable()
    if why is None:
        t0 = time.perf_counter()
        try:
            from .fmu.native import plan_platforms, platforms_line

            found, missing = plan_platforms()  # every platform whose compiler is found here
            report(f"run: building the {len(designs) + 1} native FMUs; {platforms_line(found, missing)} ...")
            fmus = {key.removeprefix(f"{FMI3_SUBDIR}/"): path
                    for key, path in build_all(dest, designs, backend="native", fmi=fmi, **case).items()}
        except FmuBuildError as exc:  # NativeBuildError included: the compiler or cmake failed
            why = str(exc).strip().splitlines()[0]
        else:
            t = time.perf_counter() - t0
            report(f"run: native FMUs built in {t:.1f} s")
            return fmus, {"status": "completed", "reason": None, "build_time": t,
                          "plant_fmu": str(fmus["plant"].relative_to(dest.parent)), "fmi_version": fmi,
                          "platforms": [p.name for p in found],
                          "platforms_left_out": {p.name: p.describe_missing() for p in missing}}
    shutil.rmtree(dest / NATIVE_SUBDIR, ignore_errors=True)
    report(f"run: native FMUs skipped: {why}")
    return None, {"status": "skipped", "reason": why}


def _cosim_native(fmus: Mapping[str, Path] | None, name: str, reference_log: np.ndarray, stop_time: float,
                  step: float, algorithm: str, progress: bool | None, report: Callable[[str], None],
                  out: Path) -> dict[str, Any] | None:
    """Co-simulate design ``name`` on the native FMUs as the pythonfmu run was, and compare the logs."""
    if fmus is None:
        return None
    report(f"run: co-simulating {name} on the native FMUs ...")
    system = closed_loop_system(fmus["plant"], fmus[name])
    try:
        result = assess(simulate(system, stop_time=stop_time, step=step, algorithm=algorithm,
                                 log_inputs=(f"{PLANT}.u",), progress=progress,
                                 progress_label=f"co-simulation {name} (native)"))
    except BaseException as exc:
        if exc.args and isinstance(exc.args[0], str):
            exc.args = (f"design {name} (native FMUs): {exc.args[0]}",) + tuple(exc.args[1:])
        raise
    diff = backend_difference(result.data, reference_log)
    return {"status": result.status, "fmu": str(Path(fmus[name]).relative_to(out)),
            "max_difference_vs_pythonfmu": diff["max"], "bit_identical": diff["bit_identical"],
            "max_difference_by_column": diff["columns"], "cosim_wall_time": result.wall_time}


def format_table(summary: Mapping[str, Any]) -> str:
    """The run's key numbers beside the paper's (markdown table)."""
    def f(v, unit=""):
        return "—" if v is None else f"{v:.3g}{unit}"

    def native(d):
        n = d.get("native")
        if not n:
            return "skipped"
        return "0 (bit-identical)" if n["bit_identical"] else f"{n['max_difference_vs_pythonfmu']:.1e}"

    lines = ["| design | peak abs x_d | paper | x_d settles | paper | phi settles | paper | peak abs u | "
             "max state dev. vs sampled ref. (RK4 / solve_ivp) | vs continuous ref.: x_d, phi | "
             "native − pythonfmu FMUs, max abs |",
             "|---|---|---|---|---|---|---|---|---|---|---|"]
    for name, d in summary["designs"].items():
        m, rep, dev = d["metrics"], d["paper_reported"] or {}, d["max_deviation_from_reference"]
        lines.append(f"| {name} | {f(m['peak_xd'], ' m')} | {f(rep.get('peak_xd'), ' m')} | "
                     f"{f(m['settle_xd'], ' s')} | {f(rep.get('settle_xd'), ' s')} | {f(m['settle_phi'], ' s')} | "
                     f"{f(rep.get('settle_phi'), ' s')} | {f(m['peak_u'], ' N')} | "
                     f"{dev['sampled_rk4']['states']:.1e} / {dev['sampled_solve_ivp']['states']:.1e} | "
                     f"{dev['continuous']['x_d']:.1e} m, {dev['continuous']['phi']:.1e} rad | {native(d)} |")
    info = summary.get("native") or {}
    if info.get("status") == "skipped":
        lines.append(f"\nnative FMUs skipped: {info['reason']}")
    return "\n".join(lines)
