"""Fixed-step co-simulation master (Gauss–Seidel or Jacobi) on fmpy: FMI 2.0 calls, FMI 3.0 FMUs behind them
(:mod:`.fmi3_binding`).

Communication points are t_k = start + k*h, k = 0..N. Both algorithms initialise
with one Gauss–Seidel propagation of all connections inside initialization mode.

* Gauss–Seidel, at each t_k: set inputs and read direct-feedthrough outputs in
  dependency order (the row logged at t_k holds these values), doStep every
  instance to t_{k+1}, then read the outputs that do not depend on connected inputs.
* Jacobi, at each t_k: read all outputs (logged at t_k), set every input from
  them, doStep every instance.

The hot loop calls the raw fmi2 functions with preallocated ctypes buffers; every
current value lives in one c_double buffer (slot 0 = time) and one c_int buffer,
and a logged row is a memmove of both into the Recorder.
"""

from __future__ import annotations

import contextlib
import ctypes
import hashlib
import inspect
import math
import time as _time
from collections.abc import Callable, Mapping, Sequence
from ctypes import c_double, c_int, c_size_t, c_uint
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Self

from ..atomic import check_output_file, check_spares_inputs
from ..checks import finite, fits_memory, positive
from ..errors import CosimError, CosimInterrupted, RunError, SystemSpecError
from ..numbers import show
from ..progress import Progress
from ..signals import describe as describe_signal
from ..signals import sigint_watch
from .binding import FmiCallFailed, FmuArchive, Slave, ModelVariable, open_fmu, status_name
from .recorder import CosimResult, PathLike, Recorder, drop_stale_partials, write_csv, write_npz
from .schedule import Op, Schedule, build_schedule
from .system import DEFAULT_ALGORITHM, Instance, System, check_algorithm, group_parameter_overrides
from .wiring import Wiring

__all__ = ["Call", "MAX_STEPS", "MEMORY_FRACTION", "Master", "PARTIAL", "PROGRESS_EVERY", "ParameterOverrides",
           "check_memory", "check_outputs", "count_steps", "partial_path", "simulate"]

PROGRESS_EVERY = 1000  # macro steps between progress-bar updates
PARTIAL = ".partial"  # a stopped run's rows go to <stem>.partial<suffix>, never over the requested file
MEMORY_FRACTION = 0.5  # a run's log may take at most this share of the memory available now
_STEP_TOLERANCE = 1e-9  # relative tolerance for "the step divides the horizon"

ParameterOverrides = Mapping[str, Mapping[str, float | int | bool | str]]


# ----------------------------------------------------------------------------------
# argument checks


def _check_step(step: float | None) -> float:
    if step is None:
        raise SystemSpecError("no communication step given (argument 'step' or the system file's \"step\")")
    return positive(step, "step", "s", error=SystemSpecError)


#: More macro steps than any run could take (at a million steps per second, 30 years): refused at once.
MAX_STEPS = 10**15


def _check_time(value: Any, what: str) -> float:
    return finite(value, what, "s", error=SystemSpecError)


def count_steps(start: float, stop: float, step: float) -> int:
    """Number of macro steps N with start + N*step == stop (relative tolerance 1e-9)."""
    if stop <= start:
        raise SystemSpecError(f"stop_time ({stop:g} s) must be greater than start_time ({start:g} s)")
    ratio = (stop - start) / step
    if not math.isfinite(ratio) or ratio > MAX_STEPS:
        raise SystemSpecError(f"the horizon [{start:g}, {stop:g}] s with a step of {step:g} s is more than "
                              f"{MAX_STEPS:.0e} steps: shorten the horizon or choose a longer step")
    n = round(ratio)
    if n < 1 or abs(n - ratio) > _STEP_TOLERANCE * max(1.0, ratio):
        raise SystemSpecError(
            f"step {step:g} s does not divide the horizon [{start:g}, {stop:g}] s "
            f"({ratio:.6g} steps); choose a step giving a whole number of steps"
        )
    return int(n)


def _check_log_every(log_every: Any) -> int:
    if isinstance(log_every, bool) or not isinstance(log_every, int) or log_every < 1:
        raise SystemSpecError(f"log_every must be an integer >= 1, got {show(log_every)}")
    return log_every


def partial_path(path: PathLike) -> Path:
    """Where a stopped run's rows go instead of ``path``: ``sim.csv`` → ``sim.partial.csv``."""
    p = Path(path)
    return p.with_name(p.stem + PARTIAL + p.suffix)


def check_outputs(system: System, csv: PathLike | None, npz: PathLike | None) -> None:
    """Refuse (SystemSpecError, before any work) output paths that are folders or unwritable, the same file
    twice, or one of the system's FMU files (``simulate x.fmu C.fmu --csv x.fmu`` would overwrite an input)."""
    inputs = [(i.fmu, f"the FMU of instance {i.name!r}") for i in system.instances if not isinstance(i.fmu, bytes)]
    seen: dict[Path, str] = {}
    for value, what in ((csv, "csv"), (npz, "npz")):
        if value is None:
            continue
        try:
            p = check_output_file(value, what)
            check_spares_inputs([(p, what), (partial_path(p), what)], inputs)
        except ValueError as exc:
            raise SystemSpecError(str(exc)) from None
        if p.resolve() in seen:
            raise SystemSpecError(f"{what} {p}: is also the {seen[p.resolve()]} file; give two different files")
        seen[p.resolve()] = what


def check_memory(rows: int, bytes_per_row: int, what: str, limit: int | None = None) -> int:
    """Refuse (SystemSpecError) a log of ``rows`` rows of ``bytes_per_row`` bytes that would take more than
    MEMORY_FRACTION of the memory available (``limit``: bytes, default from :func:`available_memory`)."""
    need = rows * bytes_per_row
    fits_memory(need, f"{what}: {rows:,} logged rows need", "log fewer rows (a larger log_every / --log-every) or "
                "shorten the horizon", fraction=MEMORY_FRACTION, error=SystemSpecError, limit=limit)
    return need


# ----------------------------------------------------------------------------------
# the plan: value buffers, slots and call sequences for one run

Call = tuple[Callable[..., int], tuple, tuple[int, str]]  # (raw function, args, (slave index, name))


@dataclass(frozen=True)
class _Item:
    """One entry of a call sequence: an FMI read/set over consecutive slots, or a copy.

    For a read/set, ``op`` is the scheduled Op and its values occupy slots
    ``start .. start+len(op.names)-1`` of buffer ``buf`` ("R" or "I"). For a copy
    (``op`` None), ``pairs`` are (destination, source) slots in ``buf``.
    """

    op: Op | None
    buf: str
    start: int
    pairs: tuple[tuple[int, int], ...] = ()


@dataclass
class _Plan:
    """Buffers, logged columns and abstract call sequences of one run.

    Sequences: ``init`` (inside initialization mode), ``reads`` (all outputs, after
    exiting it), ``once`` (unconnected logged inputs), ``pre`` (at each t_k before
    logging), ``post`` (after the doSteps).
    """

    real: ctypes.Array
    ints: ctypes.Array
    tcur: c_double
    columns: list[tuple[str, str, int]]
    init: list[_Item]
    reads: list[_Item]
    once: list[_Item]
    pre: list[_Item]
    post: list[_Item]


@dataclass
class _Calls:
    """Concrete call tuples bound to the current fmi2Components."""

    init: list[Call]
    reads: list[Call]
    once: list[Call]
    pre: list[Call]
    steps: list[Call]
    post: list[Call]


class _Layout:
    """Slot allocation in the real (c_double) and int (c_int) value buffers."""

    def __init__(self) -> None:
        self.size = {"R": 1, "I": 0}  # real slot 0 holds the time
        self.out: dict[tuple[int, str], tuple[str, int]] = {}
        self.inp: dict[tuple[int, str], tuple[str, int]] = {}

    @staticmethod
    def buffer_of(kind: str) -> str:
        return "R" if kind == "R" else "I"

    def take(self, kind: str, count: int) -> int:
        buf = self.buffer_of(kind)
        start = self.size[buf]
        self.size[buf] += count
        return start


class _Stop(RunError):
    """Internal: a call in the loop returned a status worse than fmi2Warning."""

    def __init__(self, who: tuple[int, str], status: int, phase: str) -> None:
        super().__init__(who, status, phase)
        self.who = who
        self.status = status
        self.phase = phase


def _ordered(chosen: list[tuple[str, str, int]], logged_inputs: Sequence[str]) -> list[tuple[str, str, int]]:
    """Selected outputs first, then the logged inputs (as the unselected log has them)."""
    return [c for c in chosen if c[0] not in logged_inputs] + [c for c in chosen if c[0] in logged_inputs]


def _copier(buffer: ctypes.Array, pairs: tuple[tuple[int, int], ...]) -> Callable[[], int]:
    """A call that copies source slots into dedicated input slots (status 0)."""

    def copy() -> int:
        for dst, src in pairs:
            buffer[dst] = buffer[src]
        return 0

    return copy


_FMI_TYPE = {"R": "Real", "I": "Integer", "B": "Boolean"}


# ----------------------------------------------------------------------------------
# the master


class Master:
    """A reusable co-simulation of a System.

    Construction extracts every FMU once, checks the system against the
    modelDescriptions, orders the exchange and instantiates one FMU2Slave per
    instance. :meth:`run` can be called repeatedly (instances are reset with
    fmi2Reset between runs); :meth:`close` (or the context manager) frees them and
    removes the extracted folders.

    Args:
        system: the system to simulate.
        step: communication step h [s] (default: the system's step).
        start_time: t_0 [s] (default: the system's, else 0).
        algorithm: "gauss-seidel" (default) or "jacobi".
        debug_logging: switch the FMUs' debug logging on (fmi2SetDebugLogging, all categories).
        log_sink: called with every FMU log message as it arrives ("[LEVEL] instance: text"), e.g. to print it.
    """

    def __init__(self, system: System, *, step: float | None = None, start_time: float | None = None,
                 algorithm: str | None = None, debug_logging: bool = False, log_sink: Callable[[str], None] | None = None
                 ) -> None:
        if not isinstance(system, System):
            raise SystemSpecError(f"expected a System, got {type(system).__name__}")
        self.system = system
        self.step = _check_step(step if step is not None else system.step)
        start = start_time if start_time is not None else system.start_time
        self.start_time = _check_time(0.0 if start is None else start, "start_time")
        self.algorithm = check_algorithm(algorithm or system.algorithm or DEFAULT_ALGORITHM)
        self.names = [inst.name for inst in system.instances]
        self._archives: dict[str, FmuArchive] = {}
        self._slaves: list[Slave] = []
        self._closed = False
        try:
            archives = [self._archive(inst) for inst in system.instances]
            self.interfaces = [a.interface for a in archives]
            self._wiring = Wiring(self.names, self.interfaces, system.connections)
            self._links = self._wiring.links
            self._schedule: Schedule = build_schedule(self.names, self.interfaces, self._links)
            self._defaults = [self._wiring.resolve_parameters(i, inst.parameters)
                              for i, inst in enumerate(system.instances)]
            self._slaves = [Slave(inst.name, archive, debug_logging=debug_logging, sink=log_sink)
                            for inst, archive in zip(system.instances, archives)]
            for slave in self._slaves:
                self._instantiate(slave)
        except BaseException:
            self.close()
            raise

    # -- construction helpers -----------------------------------------------------

    def _archive(self, inst: Instance) -> FmuArchive:
        if isinstance(inst.fmu, bytes):
            key = "sha256:" + hashlib.sha256(inst.fmu).hexdigest()
        else:
            key = str(Path(inst.fmu).resolve())
        if key not in self._archives:
            self._archives[key] = open_fmu(inst.fmu, f"instance {inst.name!r}")
        return self._archives[key]

    def _instantiate(self, slave: Slave) -> None:
        try:
            slave.instantiate()
        except FmiCallFailed:
            raise CosimError(
                f"{slave.name} failed at t={self.start_time:g} s: fmi2Instantiate failed — {slave.failure_message()}",
                instance=slave.name, time=self.start_time, status="fmi2Instantiate failed",
                fmu_log=list(slave.log),
            ) from None

    # -- public -------------------------------------------------------------------

    @property
    def unzip_dirs(self) -> list[Path]:
        """Folders the FMUs were extracted to (deleted by :meth:`close`)."""
        return [archive.unzipdir for archive in self._archives.values()]

    def fmu_log(self, instance: str) -> list[str]:
        """The log messages of ``instance`` in its latest run (the last ``LOG_KEEP``, oldest first)."""
        return list(self._slaves[self._wiring.index(instance)].log)

    def run(
        self,
        stop_time: float | None = None,
        *,
        parameters: ParameterOverrides | None = None,
        log_every: int = 1,
        log_inputs: Sequence[str] = (),
        columns: Sequence[str] | None = None,
        csv: PathLike | None = None,
        npz: PathLike | None = None,
        progress: bool | None = None,
        progress_label: str = "co-simulation",
        save_state: PathLike | None = None,
        load_state: PathLike | None = None,
    ) -> CosimResult:
        """Simulate from start_time to ``stop_time`` [s] and return the logged result.

        Args:
            stop_time: end of the horizon [s] (default: the system's stop_time).
            parameters: per-instance start values for this run, over the Instance ones,
                e.g. ``{"plant": {"phi0": 0.3}}``.
            log_every: log every n-th communication point (the last one always).
            log_inputs: extra inputs to log, as "instance.variable".
            columns: log only these outputs/logged inputs ("instance.variable"; "time" always); None: all.
            csv, npz: files to write atomically when the run completes; checked before the run starts.
            progress: tqdm bar on/off; None = only when stderr is a terminal (:mod:`ipoc_cosim.progress`);
            progress_label: its label.
            save_state: write every instance's serialized FMU state at ``stop_time`` to this file
                (:mod:`.state_file`; the FMUs must be able to serialize their state) when the run completes.
            load_state: a file ``save_state`` wrote: each instance's state is restored after initialization
                (same GUID / instantiationToken required), and the run goes on from the file's time, which
                must be start_time.

        Raises:
            SystemSpecError (an InputError) for invalid arguments, before any FMU call; CosimError when an FMU
            fails or the run is interrupted (partial result in ``err.result``). A stopped run never replaces
            ``csv``/``npz``: its rows go to :func:`partial_path` of each (``sim.partial.csv``), and the
            error message says which file holds how many rows (``err.saved``: path → rows).
        """
        if self._closed:
            raise SystemSpecError("this Master is closed")
        check_outputs(self.system, csv, npz)
        stop = stop_time if stop_time is not None else self.system.stop_time
        if stop is None:
            raise SystemSpecError("no stop_time given (argument or the system file's \"stop_time\")")
        stop = _check_time(stop, "stop_time")
        n_steps = count_steps(self.start_time, stop, self.step)
        every = _check_log_every(log_every)
        params = self._merge_parameters(parameters)
        restore = self._states_to_load(load_state)
        plan = self._build_plan(self._check_log_inputs(log_inputs), columns)
        rows = n_steps // every + 3
        check_memory(rows, 8 * (len(plan.real) + len(plan.columns) + 1) + 4 * len(plan.ints),
                     f"a run of {n_steps:,} steps of {self.step:g} s")
        recorder = Recorder(rows, plan.real, plan.ints, plan.columns)
        started = _time.perf_counter()
        error: CosimError | None = None
        fmu_states: list[bytes] | None = None
        with sigint_watch() as pressed:
            try:
                for slave in self._slaves:
                    slave.prepare()
                calls = self._bind(plan)
                self._initialize(calls, plan, params, stop, restore)
                self._advance(calls, plan, recorder, n_steps, every, progress, progress_label)
                fmu_states = [s.save_state() for s in self._slaves] if save_state is not None else None
            except (_Stop, FmiCallFailed, KeyboardInterrupt) as exc:
                error = self._describe_failure(exc, plan, recorder, signals=list(pressed))
            finally:
                for slave in self._slaves:
                    slave.terminate()
        result = CosimResult(
            data=recorder.finish(),
            status="completed" if error is None else "stopped",
            message=None if error is None else str(error),
            steps=n_steps if error is None else self._steps_done(error.time),
            wall_time=_time.perf_counter() - started,
            step=self.step,
            algorithm=self.algorithm,
            start_time=self.start_time,
            stop_time=stop,
            unconnected=tuple(f"{self.names[i]}.{u}" for i, iface in enumerate(self.interfaces)
                              for u in iface.inputs if not self._wiring.is_connected(i, u) and u not in params[i]),
        )
        if error is None:
            self._write(result, csv, npz)
            if save_state is not None and fmu_states is not None:
                from .state_file import write_states

                write_states(save_state, stop, {name: (iface.guid, iface.fmi_version, data) for name, iface, data
                                                in zip(self.names, self.interfaces, fmu_states)})
            return result
        saved = self._write(result, partial_path(csv) if csv is not None else None,
                            partial_path(npz) if npz is not None else None)
        drop_stale_partials(saved)
        error.saved = {str(p): len(result) for p in saved}
        if saved:
            kept = [str(f) for f in (csv, npz) if f is not None and Path(f).exists()]
            note = (f"; {len(result)} row{'s' if len(result) != 1 else ''} so far in "
                    + " and ".join(str(p) for p in saved)
                    + (f" ({', '.join(kept)} left as {'it was' if len(kept) == 1 else 'they were'})" if kept else ""))
            error.args = (error.args[0] + note,) + error.args[1:]
            result.message = str(error)
        error.result = result
        raise error

    def close(self) -> None:
        """Free every instance, unload the libraries and delete the extracted FMUs."""
        if getattr(self, "_closed", True):
            return
        self._closed = True
        for slave in self._slaves:
            with contextlib.suppress(Exception):  # best effort: free the others regardless
                slave.close()
        for archive in self._archives.values():
            archive.remove()
        self._archives.clear()

    def __enter__(self) -> Self:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def __del__(self) -> None:
        with contextlib.suppress(Exception):
            self.close()

    # -- run helpers ----------------------------------------------------------------

    def _merge_parameters(self, overrides: ParameterOverrides | None) -> list[dict[str, tuple[ModelVariable, Any]]]:
        merged = [dict(d) for d in self._defaults]
        for inst, values in group_parameter_overrides(self.names, overrides).items():
            i = self._wiring.index(inst)
            merged[i].update(self._wiring.resolve_parameters(i, values))
        return merged

    def _check_log_inputs(self, log_inputs: Sequence[str]) -> list[tuple[int, str]]:
        if isinstance(log_inputs, str):
            log_inputs = (log_inputs,)
        chosen: list[tuple[int, str]] = []
        for item in log_inputs:
            inst, dot, name = str(item).partition(".")
            if not dot or inst not in self.names:
                raise SystemSpecError(f"log_inputs: {item!r} is not 'instance.input'; instances: {', '.join(self.names)}")
            i = self._wiring.index(inst)
            var = self._wiring.variable(i, name, "input", f"log_inputs {item!r}")
            if var.kind == "S":
                raise SystemSpecError(f"log_inputs: {item} is a String input and cannot be logged as a number")
            if (i, name) in chosen:
                raise SystemSpecError(f"log_inputs: {item} is listed twice")
            chosen.append((i, name))
        return chosen

    # -- plan -------------------------------------------------------------------------

    def _build_plan(self, log_inputs: list[tuple[int, str]], selected: Sequence[str] | None = None) -> _Plan:
        """Allocate value slots and lay out the call sequences of the chosen algorithm."""
        sched = self._schedule
        layout = _Layout()
        self._layout_outputs(layout, [op for op in sched.exchange if op.action == "read"])
        gs = self.algorithm == "gauss-seidel"
        exchange_sets = [op for op in sched.exchange if op.action == "set"]
        loop_sets = exchange_sets if gs else self._jacobi_sets()
        slots = {op: self._set_slots(layout, op) for op in dict.fromkeys(exchange_sets + loop_sets)}
        for op in loop_sets:
            buf, start, _ = slots[op]
            for k, name in enumerate(op.names):
                layout.inp[(op.inst, name)] = (buf, start + k)
        once = []
        for i, name in log_inputs:
            if (i, name) not in layout.inp:
                kind = self.interfaces[i].variables[name].kind
                start = layout.take(kind, 1)
                layout.inp[(i, name)] = (layout.buffer_of(kind), start)
                once.append(_Item(Op("read", i, kind, (name,)), layout.buffer_of(kind), start))
        exchange = self._sequence(layout, sched.exchange, slots)
        nft_reads = self._block_reads(layout, lambda i, o: o not in sched.feedthrough[i])
        all_reads = self._block_reads(layout, lambda i, o: True)
        real = (c_double * layout.size["R"])()
        ints = (c_int * max(layout.size["I"], 1))()
        return _Plan(
            real=real,
            ints=ints,
            tcur=c_double.from_buffer(real, 0),
            columns=self._select(self._columns(layout, log_inputs), selected,
                                 [f"{self.names[i]}.{name}" for i, name in log_inputs]),
            init=nft_reads + exchange,
            reads=all_reads,
            once=once,
            pre=exchange if gs else all_reads + self._sequence(layout, loop_sets, slots),
            post=nft_reads if gs else [],
        )

    def _layout_outputs(self, layout: _Layout, ft_reads: list[Op]) -> None:
        """Per (instance, kind): outputs without feedthrough first, then feedthrough ones in exchange order."""
        ft_order = {(op.inst, name): (pos, k) for pos, op in enumerate(ft_reads) for k, name in enumerate(op.names)}
        for i, iface in enumerate(self.interfaces):
            for kind in ("R", "I", "B"):
                names = [o for o in iface.outputs if iface.variables[o].kind == kind]
                names.sort(key=lambda o: (1,) + ft_order[(i, o)] if (i, o) in ft_order else (0, 0, 0))
                start = layout.take(kind, len(names))
                for k, name in enumerate(names):
                    layout.out[(i, name)] = (layout.buffer_of(kind), start + k)

    def _set_slots(self, layout: _Layout, op: Op) -> tuple[str, int, tuple[tuple[int, int], ...]]:
        """Slots of a set op: its sources' slots if consecutive (no copy), else dedicated ones plus copy pairs."""
        source = {(link.dst, link.input): (link.src, link.output) for link in self._links}
        slots = [layout.out[source[(op.inst, u)]][1] for u in op.names]
        buf = layout.buffer_of(op.kind)
        if all(slot == slots[0] + k for k, slot in enumerate(slots)):
            return buf, slots[0], ()
        start = layout.take(op.kind, len(op.names))
        return buf, start, tuple((start + k, slot) for k, slot in enumerate(slots))

    def _sequence(self, layout: _Layout, ops: list[Op], slots: dict) -> list[_Item]:
        """Items for scheduled ops; a set with dedicated slots is preceded by its copy."""
        items: list[_Item] = []
        for op in ops:
            if op.action == "read":
                buf, start = layout.out[(op.inst, op.names[0])]
                items.append(_Item(op, buf, start))
                continue
            buf, start, pairs = slots[op]
            if pairs:
                items.append(_Item(None, buf, start, pairs))
            items.append(_Item(op, buf, start))
        return items

    def _jacobi_sets(self) -> list[Op]:
        """One set per (instance, kind) over all its connected inputs."""
        ops: list[Op] = []
        for i, iface in enumerate(self.interfaces):
            for kind in ("R", "I", "B"):
                names = tuple(u for u in iface.inputs if self._wiring.is_connected(i, u) and iface.variables[u].kind == kind)
                if names:
                    ops.append(Op("set", i, kind, names))
        return ops

    def _block_reads(self, layout: _Layout, keep: Callable[[int, str], bool]) -> list[_Item]:
        """One read per (instance, kind) over the kept outputs, in slot order."""
        items = []
        for i, iface in enumerate(self.interfaces):
            for kind in ("R", "I", "B"):
                names = [o for o in iface.outputs if iface.variables[o].kind == kind and keep(i, o)]
                if names:
                    names.sort(key=lambda o: layout.out[(i, o)][1])
                    buf, start = layout.out[(i, names[0])]
                    items.append(_Item(Op("read", i, kind, tuple(names)), buf, start))
        return items

    @staticmethod
    def _select(columns: list[tuple[str, str, int]], selected: Sequence[str] | None,
                logged_inputs: Sequence[str] = ()) -> list[tuple[str, str, int]]:
        """The logged columns restricted to ``selected`` (in that order) plus the logged inputs; unknown names
        are refused."""
        if selected is None:
            return columns
        if isinstance(selected, str):
            selected = (selected,)
        by_name = {c[0]: c for c in columns}
        chosen = [c for c in columns if c[0] in logged_inputs and c[0] not in selected]
        for name in selected:
            if name == "time":
                continue
            if name not in by_name:
                names = [c[0] for c in columns]
                shown = ", ".join(names[:12]) + (f", ... ({len(names)} in total)" if len(names) > 12 else "")
                raise SystemSpecError(f"columns: {name!r} is not a logged output or logged input; available: {shown}")
            if by_name[name] in chosen:
                raise SystemSpecError(f"columns: {name} is listed twice")
            chosen.append(by_name[name])
        return _ordered(chosen, logged_inputs)

    def _columns(self, layout: _Layout, log_inputs: list[tuple[int, str]]) -> list[tuple[str, str, int]]:
        columns = []
        for i, iface in enumerate(self.interfaces):
            for o in iface.outputs:
                if iface.variables[o].kind != "S":
                    buf, slot = layout.out[(i, o)]
                    columns.append((f"{self.names[i]}.{o}", buf, slot))
        for i, name in log_inputs:
            buf, slot = layout.inp[(i, name)]
            columns.append((f"{self.names[i]}.{name}", buf, slot))
        return columns

    def _bind(self, plan: _Plan) -> _Calls:
        """Concrete raw calls for the plan, bound to the current components."""

        def bind(items: list[_Item]) -> list[Call]:
            return [self._call(plan, item) for item in items]

        h = c_double(self.step)
        steps = [(s.do_step, (s.component, plan.tcur, h, 1), (j, "fmi2DoStep")) for j, s in enumerate(self._slaves)]
        return _Calls(bind(plan.init), bind(plan.reads), bind(plan.once), bind(plan.pre), steps, bind(plan.post))

    def _call(self, plan: _Plan, item: _Item) -> Call:
        buffer = plan.real if item.buf == "R" else plan.ints
        if item.op is None:
            return (_copier(buffer, item.pairs), (), (-1, "copy"))
        op = item.op
        slave = self._slaves[op.inst]
        variables = self.interfaces[op.inst].variables
        n = len(op.names)
        vrs = (c_uint * n)(*(variables[name].vr for name in op.names))
        ctype = c_double if item.buf == "R" else c_int
        view = (ctype * n).from_buffer(buffer, item.start * ctypes.sizeof(ctype))
        functions = slave.get if op.action == "read" else slave.set
        name = ("fmi2Get" if op.action == "read" else "fmi2Set") + _FMI_TYPE[op.kind]
        return (functions[op.kind], (slave.component, vrs, c_size_t(n), view), (op.inst, name))

    # -- stepping -----------------------------------------------------------------------

    def _states_to_load(self, load_state: PathLike | None) -> list[bytes] | None:
        """The serialized states of ``load_state`` in instance order, checked; None without a file."""
        if load_state is None:
            return None
        from .state_file import read_states

        saved = read_states(load_state)
        if saved.time != self.start_time:
            raise SystemSpecError(f"--load-state {load_state}: the states were saved at t = {saved.time!r} s; the "
                                  f"run must start there (start_time / --start {saved.time!r})")
        return saved.check(self.names, [i.guid for i in self.interfaces], f"--load-state {load_state}")

    def _initialize(self, calls: _Calls, plan: _Plan, params: list[dict[str, tuple[ModelVariable, Any]]],
                    stop: float, restore: list[bytes] | None = None) -> None:
        """setupExperiment, start values, enter init mode, one propagation, exit, (restore saved FMU states,)
        read outputs."""
        plan.tcur.value = self.start_time
        for slave, values in zip(self._slaves, params):
            slave.setup_experiment(self.start_time, stop)
            for var, value in values.values():
                slave.set_value(var, value)
        for slave in self._slaves:
            slave.enter_initialization_mode()
        _execute(calls.init, "init")
        for slave in self._slaves:
            slave.exit_initialization_mode()
        for slave, data in zip(self._slaves, restore or ()):
            slave.load_state(data)
        _execute(calls.reads, "init")
        _execute(calls.once, "init")

    def _advance(self, calls: _Calls, plan: _Plan, recorder: Recorder, n_steps: int, every: int,
                 progress: bool | None, label: str = "co-simulation") -> None:
        """Communication points 0..N: the loop in chunks (progress updates), then the last exchange and row."""
        bar = Progress.choose(progress, n_steps, 0, label, unit="step", lines=False, leave=False)
        try:
            k = 0
            while k < n_steps:
                chunk = min(PROGRESS_EVERY, n_steps - k)
                _steps(calls, plan.tcur, recorder, self.start_time, self.step, k, k + chunk, every)
                k += chunk
                plan.tcur.value = self.start_time + k * self.step  # k steps are done
                bar.update(chunk)
            plan.tcur.value = self.start_time + n_steps * self.step
            _execute(calls.pre, "exchange")
            recorder.append()
        finally:
            bar.close()

    # -- failures -------------------------------------------------------------------

    def _describe_failure(self, exc: BaseException, plan: _Plan, recorder: Recorder, *,
                          signals: Sequence[int] = ()) -> CosimError:
        """The CosimError for a run stopped by ``exc``; ``signals``: the SIGINT/SIGTERM that arrived during the
        run, so an FMU failure is the KeyboardInterrupt that its Python side caught (pythonfmu reports
        fmi2Fatal)."""
        t = plan.tcur.value
        signum = signals[0] if signals else int(getattr(exc, "signum", 0) or 2)
        how = describe_signal(signum)
        if isinstance(exc, KeyboardInterrupt):
            return CosimInterrupted(f"{how} at t={t:g} s", instance=None, time=t,
                                    status="KeyboardInterrupt", signum=signum)
        if signals:
            slave = exc.slave if isinstance(exc, FmiCallFailed) else self._slaves[exc.who[0]]
            slave.note_failure(exc.status)  # the instance did fail the call: re-instantiated next run
            if isinstance(exc, _Stop) and exc.phase == "step" and recorder.last_time() != t:
                recorder.append()
            return CosimInterrupted(f"{how} at t={t:g} s (inside {slave.name}, which "
                                    f"reported it as {status_name(exc.status)})", instance=slave.name, time=t,
                                    status="KeyboardInterrupt", fmu_log=list(slave.log), signum=signum)
        if isinstance(exc, FmiCallFailed):
            slave, function, status = exc.slave, exc.function, exc.status
        else:
            slave, function, status = self._slaves[exc.who[0]], exc.who[1], exc.status
            slave.note_failure(status)
            if exc.phase == "step" and recorder.last_time() != t:
                recorder.append()  # every value at t_k was read before the failing doStep
            elif exc.phase == "post":
                t = self.start_time + (self._steps_done(t) + 1) * self.step
        label = f"{function} returned {status_name(status)}"
        message = f"{slave.name} failed at t={t:g} s: {label} — {slave.failure_message()}"
        return CosimError(message, instance=slave.name, time=t, status=label, fmu_log=list(slave.log))

    def _steps_done(self, t: float) -> int:
        """Macro steps completed when stopping at communication point ``t`` [s]."""
        return max(0, round((t - self.start_time) / self.step))

    @staticmethod
    def _write(result: CosimResult, csv: PathLike | None, npz: PathLike | None) -> list[Path]:
        written = []
        if csv is not None:
            written.append(write_csv(csv, result.data))
        if npz is not None:
            written.append(write_npz(npz, result.data, result.metadata()))
        return written


# ----------------------------------------------------------------------------------
# loop functions


def _execute(calls: list[Call], phase: str) -> None:
    for fn, args, who in calls:
        status = fn(*args)
        if status > 1:
            raise _Stop(who, status, phase)


def _steps(calls: _Calls, tcur: c_double, recorder: Recorder, t0: float, h: float, k_from: int, k_to: int,
           every: int) -> None:
    """Communication points k_from..k_to-1: exchange, log, doStep, post reads. The hot loop."""
    pre, steps, post = calls.pre, calls.steps, calls.post
    append = recorder.append
    for k in range(k_from, k_to):
        tcur.value = t0 + k * h
        for fn, args, who in pre:
            status = fn(*args)
            if status > 1:
                raise _Stop(who, status, "exchange")
        if k % every == 0:
            append()
        for fn, args, who in steps:
            status = fn(*args)
            if status > 1:
                raise _Stop(who, status, "step")
        for fn, args, who in post:
            status = fn(*args)
            if status > 1:
                raise _Stop(who, status, "post")


# ----------------------------------------------------------------------------------
# one-shot convenience


def simulate(
    system: System,
    stop_time: float | None = None,
    *,
    step: float | None = None,
    start_time: float | None = None,
    algorithm: str | None = None,
    debug_logging: bool = False,
    log_sink: Callable[[str], None] | None = None,
    **run_options: Any,
) -> CosimResult:
    """Build a Master, run it once and close it; see :class:`Master` and :meth:`Master.run`.

    ``run_options``: the keywords of :meth:`Master.run` (parameters, log_every, log_inputs, columns, csv, npz,
    progress, progress_label). Unknown keywords and the output paths (:func:`check_outputs`) are checked
    before any FMU is opened."""
    unknown = sorted(set(run_options) - _RUN_KEYWORDS)
    if unknown:
        raise TypeError(f"simulate() got unexpected keyword argument(s) {', '.join(unknown)}")
    if isinstance(system, System):
        check_outputs(system, run_options.get("csv"), run_options.get("npz"))
    with Master(system, step=step, start_time=start_time, algorithm=algorithm, debug_logging=debug_logging,
                log_sink=log_sink) as master:
        return master.run(stop_time, **run_options)


#: The keywords :func:`simulate` passes on to :meth:`Master.run` (its keyword-only parameters).
_RUN_KEYWORDS = frozenset(n for n, p in inspect.signature(Master.run).parameters.items()
                          if p.kind is p.KEYWORD_ONLY)
