"""A fixed-step co-simulation master on the harness's FMU driver (:mod:`harness.fmi`).

FMUs coupled by connections (``"motor.speed -> linkage.crank_speed"``) step on t_k = t0 + k·h in
Gauss–Seidel order (each component reads its inputs just before its step, in ``order``) or Jacobi
(all step from the inputs of t_k, then exchange, as libcosim). Every FMI call is checked; the
instances are always freed, except after fmi2Fatal (docs/fmi.md). Results are structured arrays,
``time`` first, then ``component.variable`` fields, one row per communication point.
"""
from __future__ import annotations

import math
import sys
from dataclasses import dataclass
from typing import Callable, Iterable, Mapping, Sequence

import numpy as np

from .fmi import Archive, FmiError, Instance, fmu_path
from .results import structured

__all__ = ["FmiError", "Connection", "CosimMaster", "Progress", "run", "simulate", "ALGORITHMS", "parse_connections"]

ALGORITHMS = ("gauss-seidel", "jacobi")


@dataclass(frozen=True)
class Connection:
    """source "component.output" → target "component.input"."""
    source: str
    target: str


def _split(qualified: str) -> tuple[str, str]:
    component, dot, variable = qualified.partition(".")
    if not dot or not component or not variable:
        raise ValueError(f"variable names must be 'component.variable', got {qualified!r}")
    return component, variable


def _by_component(qualified: Iterable[str], known=None) -> dict[str, list[str]]:
    """{component: [variable, ...]} of "component.variable" names (each component in `known`, if given)."""
    out: dict[str, list[str]] = {}
    for q in qualified:
        comp, var = _split(q)
        if known is not None and comp not in known:
            raise ValueError(f"{q!r}: no component {comp!r}; components: {sorted(known)}")
        out.setdefault(comp, []).append(var)
    return out


def parse_connections(connections) -> tuple[Connection, ...]:
    """Connections from Connection objects, (source, target) pairs or "a.x -> b.y" strings."""
    out = []
    for c in connections:
        if isinstance(c, Connection):
            out.append(c)
        elif isinstance(c, str):
            source, arrow, target = c.partition("->")
            if not arrow:
                raise ValueError(f"a connection string must read 'a.x -> b.y', got {c!r}")
            out.append(Connection(source.strip(), target.strip()))
        else:
            source, target = c
            out.append(Connection(str(source), str(target)))
    for c in out:
        _split(c.source)
        _split(c.target)
    return tuple(out)


# --------------------------------------------------------------------------- master

class CosimMaster:
    """Fixed-step co-simulation of FMI 2.0 FMUs (a context manager): ``with CosimMaster(fmus,
    connections, 5e-4) as m: m.initialize(); m.run(2.0, record=["motor.speed"])``.

    components : name → FMU path or harness.fmi.Archive;  step_size : h [s], > 0;  start_time : t0 [s]
    order : stepping (Gauss–Seidel) and initialization order (default: that of ``components``)
    parameters : "component.variable" → value, set before initialization (inputs included)
    stop_time : for fmi2SetupExperiment (every instance logs all categories; a warning stops the run)
    time_resolution : None (t_k = t0 + k·h in doubles) or a tick [s]: t_k counted in whole ticks and
        h = t_k+1 − t_k, as libcosim forms the arguments of fmi2DoStep (integer nanoseconds)
    """

    def __init__(self, components: Mapping[str, object], connections: Iterable, step_size: float, *,
                 start_time: float = 0.0, algorithm: str = "gauss-seidel",
                 order: Sequence[str] | None = None, parameters: Mapping[str, object] | None = None,
                 stop_time: float | None = None, time_resolution: float | None = None):
        if not (isinstance(step_size, (int, float)) and math.isfinite(step_size) and step_size > 0):
            raise ValueError(f"step_size must be > 0 [s], got {step_size!r}")
        if not math.isfinite(start_time):
            raise ValueError(f"start_time must be finite [s], got {start_time!r}")
        if algorithm not in ALGORITHMS:
            raise ValueError(f"algorithm must be one of {ALGORITHMS}, got {algorithm!r}")
        if not components:
            raise ValueError("components must name at least one FMU")
        self.step_size, self.start_time, self._ticks = float(step_size), float(start_time), None
        if time_resolution is not None:
            per_second = round(1.0 / time_resolution)
            if not (per_second >= 1 and math.isclose(per_second * time_resolution, 1.0, rel_tol=1e-12)):
                raise ValueError(f"time_resolution must be 1/N s for an integer N, got {time_resolution!r}")
            h_ticks, t0_ticks = round(step_size * per_second), round(start_time * per_second)
            for name, value, ticks in (("step_size", step_size, h_ticks), ("start_time", start_time, t0_ticks)):
                if not math.isclose(ticks / per_second, value, rel_tol=1e-12, abs_tol=0.5 / per_second * 1e-3):
                    raise ValueError(f"{name} must be a whole number of ticks of {time_resolution!r} s, got {value!r}")
            if h_ticks < 1:
                raise ValueError(f"step_size must be at least one tick of {time_resolution!r} s, got {step_size!r}")
            self._ticks = (t0_ticks, h_ticks, per_second)
            self.step_size = h_ticks / per_second
            self.start_time = t0_ticks / per_second
        self.stop_time, self.algorithm = stop_time, algorithm
        self.archives = {name: Archive.load(a) for name, a in components.items()}
        self.order = tuple(order) if order else tuple(self.archives)
        if sorted(self.order) != sorted(self.archives):
            raise ValueError(f"order must list each component once, got {list(self.order)} for "
                             f"{sorted(self.archives)}")
        self.connections = parse_connections(connections)
        for c in self.connections:
            for qualified, causality in ((c.source, "output"), (c.target, "input")):
                comp, var = _split(qualified)
                if comp not in self.archives:
                    raise ValueError(f"connection {c.source} -> {c.target}: no component {comp!r}")
                v = self.archives[comp].variables.get(var)
                if v is None:
                    raise ValueError(f"connection {c.source} -> {c.target}: "
                                     f"{self.archives[comp].path.name} has no variable {var!r}")
                if v.causality != causality or v.type != "Real":
                    raise ValueError(f"connection {c.source} -> {c.target}: {qualified} must be a Real "
                                     f"{causality}, got a {v.type} {v.causality}")
        targets = [c.target for c in self.connections]
        if len(set(targets)) != len(targets):
            raise ValueError(f"each input may have one source, got {targets}")
        self.parameters = dict(parameters or {})
        _by_component(self.parameters, self.archives)
        self.instances: dict[str, Instance] = {}
        self._k, self._links, self._initialized, self._closed = 0, None, False, False

    # -- lifecycle -------------------------------------------------------------
    def __enter__(self) -> "CosimMaster":
        try:
            self.instantiate()
        except BaseException:
            self.close()
            raise
        return self

    def __exit__(self, *exc):
        self.close()
        return False

    def close(self):
        """Terminate and free every instance (nothing after an fmi2Fatal); idempotent."""
        if self._closed:
            return
        self._closed = True
        fatal = any(i.state == "fatal" for i in self.instances.values())
        errors = []
        for inst in self.instances.values():
            try:
                inst.close(fatal)
            except Exception as exc:  # keep freeing the others
                errors.append(f"{inst.name}: {exc}")
        if errors:
            raise RuntimeError("freeing the instances failed: " + "; ".join(errors))

    def instantiate(self):
        """Load and instantiate every component; set parameters and start values."""
        for name in self.order:
            self.instances[name] = Instance(self.archives[name], name, logging_on=True)
        for name in self.order:
            self.instances[name].set({_split(q)[1]: v for q, v in self.parameters.items() if _split(q)[0] == name})

    def time_at(self, k: int) -> float:
        """Communication point t_k = t0 + k h [s] (from the counter, never accumulated)."""
        if self._ticks is not None:
            t0, h, per_second = self._ticks
            return (t0 + k * h) / per_second
        return self.start_time + k * self.step_size

    @property
    def time(self) -> float:
        """Current communication point t_k [s]."""
        return self.time_at(self._k)

    def _connection_plan(self):
        """Per target component: (source instance reader, target writer) pairs, built once."""
        plan: dict[str, list] = {name: [] for name in self.order}
        grouped: dict[tuple[str, str], list[Connection]] = {}
        for c in self.connections:
            grouped.setdefault((_split(c.source)[0], _split(c.target)[0]), []).append(c)
        for (src, dst), conns in grouped.items():
            reader = self.instances[src].real_reader([_split(c.source)[1] for c in conns])
            writer = self.instances[dst].real_writer([_split(c.target)[1] for c in conns])
            plan[dst].append((src, reader, writer))
        return plan

    def initialize(self):
        """setupExperiment, enter initialization mode, set connected inputs in order, exit."""
        if self._initialized:
            raise RuntimeError("initialize() was called already")
        t0 = self.start_time
        for name in self.order:
            self.instances[name].setup(t0, self.stop_time)
        for name in self.order:
            self.instances[name].enter_initialization(t0)
        self._links = self._connection_plan()
        done: set[str] = set()
        pending = []
        for name in self.order:
            for src, reader, writer in self._links[name]:
                if src in done or src == name:
                    writer(reader(t0), t0)
                else:
                    pending.append((reader, writer))
            done.add(name)
        for reader, writer in pending:
            writer(reader(t0), t0)
        for name in self.order:
            self.instances[name].exit_initialization(t0)
        self._initialized = True
        self._k = 0

    def set(self, values: Mapping[str, object]):
        """Set variables by "component.variable" (e.g. an unconnected input between steps)."""
        for comp, names in _by_component(values, self.instances).items():
            self.instances[comp].set({n: values[f"{comp}.{n}"] for n in names}, time=self.time)

    def get(self, qualified: str):
        """Value of "component.variable" now (Real, Integer or Boolean)."""
        comp, var = _split(qualified)
        if comp not in self.instances:
            raise ValueError(f"no component {comp!r}")
        return self.instances[comp].get_value(var, time=self.time)

    def do_step(self):
        """One communication step t_k → t_k+1 in the chosen ordering."""
        if not self._initialized:
            raise RuntimeError("call initialize() first")
        t = self.time
        t_next = self.time_at(self._k + 1)
        h = self.step_size if self._ticks is None else t_next - t
        if self.algorithm == "jacobi":
            for name in self.order:
                self.instances[name].step(t, h)
            for name in self.order:
                for _, reader, writer in self._links[name]:
                    writer(reader(t_next), t_next)
        else:
            for name in self.order:
                for _, reader, writer in self._links[name]:
                    writer(reader(t), t)
                self.instances[name].step(t, h)
        self._k += 1

    def run(self, stop_time: float, record: Sequence[str] = (),
            progress: Callable[[int, int], None] | None = None) -> np.ndarray:
        """Step to stop_time [s] (a whole number of steps): the Real "component.variable" names of
        `record` at every communication point from the current one; progress(k, n) after each step."""
        if not self._initialized:
            self.initialize()
        n_float = (stop_time - self.time) / self.step_size
        n = int(round(n_float))
        if n < 0 or not math.isclose(n, n_float, rel_tol=1e-9, abs_tol=1e-6):
            raise ValueError(f"stop_time - current time must be a whole number of steps of {self.step_size!r} s, "
                             f"got {stop_time - self.time!r} s")
        by_comp = _by_component(record, self.instances)
        readers = [self.instances[comp].real_reader(vars_) for comp, vars_ in by_comp.items()]
        columns = [f"{comp}.{v}" for comp, vars_ in by_comp.items() for v in vars_]
        data = np.empty((n + 1, len(columns)))
        times = np.array([self.time_at(self._k + i) for i in range(n + 1)])
        for i in range(n + 1):
            if i:
                self.do_step()
            data[i] = [x for read in readers for x in read(self.time)]
            if i and progress is not None:
                progress(i, n)
        return structured({"time": times, **{c: data[:, columns.index(c)] for c in record}})


def run(components: Mapping[str, object], connections: Iterable, step_size: float, stop_time: float, *,
        record: Sequence[str] = (), progress: Callable[[int, int], None] | None = None,
        **kwargs) -> np.ndarray:
    """Instantiate, initialize, run to stop_time [s] and free (keywords: CosimMaster's): the record."""
    kwargs.setdefault("stop_time", stop_time)
    with CosimMaster(components, connections, step_size, **kwargs) as master:
        master.initialize()
        return master.run(stop_time, record=record, progress=progress)


def simulate(fmu, stop_time: float, output_interval: float, start_values: Mapping[str, object] | None = None,
             outputs: Sequence[str] | None = None, fmu_dir=None, progress: Callable[[int, int], None] | None = None,
             ) -> np.ndarray:
    """One FMU (a name in fmu_dir, default build/fmus, or a path) alone on the master at the step
    output_interval [s], inputs held at start_values: `outputs` (default all) named as in its
    modelDescription, ``time`` first."""
    archive = Archive.load(fmu_path(fmu, fmu_dir))
    if outputs is None:
        outputs = [v.name for v in archive.model_description.modelVariables if v.causality == "output"]
    result = run({"fmu": archive}, (), output_interval, stop_time,
                 parameters={f"fmu.{k}": v for k, v in (start_values or {}).items()},
                 record=[f"fmu.{n}" for n in outputs], progress=progress)
    result.dtype.names = ("time", *outputs)
    return result


class Progress:
    """A progress callback for `CosimMaster.run`: prints "label: NN %" to stderr every 10 %."""

    def __init__(self, label: str, enabled: bool = True):
        self.label, self.enabled, self.last = label, enabled, -1

    def __call__(self, k: int, n: int):
        if not self.enabled:
            return
        pct = (100 * k) // n
        if pct // 10 != self.last // 10 or k == n:
            self.last = pct
            print(f"  {self.label}: {pct:3d} %", file=sys.stderr, flush=True)
