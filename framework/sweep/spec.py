"""Sweep files: a base run config and the axes to vary, expanded into validated runs.

A sweep file::

    name: grasp-users              # default: the file's name
    base: ../quickstart.yaml       # any run config, relative to this file
    set: {loop.duration_s: 20}     # fixed overrides of every run (dotted paths)
    grid:                          # every combination
      embedder.type: [pca, isomap]
      embedder.to_pose_method: [nearest, barycentric]
    list:                          # zipped: the i-th values go together
      loop.rate_hz: [30, 60]
      robot.time_step: [0.0167, 0.0083]
    random:                        # n seeded draws
      n: 8
      seed: 0
      axes:
        input.throughput: {uniform: [8, 16]}
    seeds: 10                      # each point with seeds 0..9 (or a list of seeds)
    resources: {num_cpus: 1}       # what one run takes on a Ray node
    metrics: [grasp.success_rate]  # summarised and plotted (dotted names of the results table)

An axis's values are a list, or a mapping ``label: value`` (the label names the value in the
results table and the plots: whole sections, ``embedder: {pca: {type: pca}, ...}``). The kinds
combine as a product: grid points x list points x random draws, then x seeds.

Every run is an ordinary ``sparsectl run BASE --set ...``: the overrides go through
:func:`sparsectl.config.load` (shallow paths first, so a whole-section axis is set before an axis
inside that section), and each run's resolved config is validated before anything runs. A
problem of a generated config is reported at the sweep file's line of the axis value that caused
it, naming the axis and the value.
"""

from __future__ import annotations

import hashlib
import itertools
import json
import math
import shlex
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Annotated, Any

import numpy as np
import yaml
from pydantic import BaseModel, ConfigDict, Field, ValidationError

from sparsectl import config as cfg
from sparsectl.config import ConfigError, Problem, RunConfig
from sparsectl.registry import Registry

__all__ = ["AxisValue", "RunSpec", "Sweep", "load_sweep", "run_id"]

AXIS_KINDS = ("grid", "list", "random")

Bounds = Annotated[list[float], Field(min_length=2, max_length=2)]


class Uniform(BaseModel):
    model_config = ConfigDict(extra="forbid")
    uniform: Bounds = Field(description="[low, high]: a float drawn uniformly.")


class LogUniform(BaseModel):
    model_config = ConfigDict(extra="forbid")
    log_uniform: Bounds = Field(description="[low, high] > 0: uniform in log space.")


class IntRange(BaseModel):
    model_config = ConfigDict(extra="forbid")
    integer: Annotated[list[int], Field(min_length=2, max_length=2)] = Field(
        description="[low, high]: an integer, both ends included."
    )


class Choice(BaseModel):
    model_config = ConfigDict(extra="forbid")
    choice: list[Any] = Field(min_length=1, description="One of these values.")


Distribution = Uniform | LogUniform | IntRange | Choice


class RandomAxes(BaseModel):
    model_config = ConfigDict(extra="forbid")
    n: int = Field(ge=1, description="Number of draws.")
    seed: int = Field(0, ge=0, description="Seed of the draws (the same file gives the same runs).")
    axes: dict[str, Distribution] = Field(min_length=1, description="Dotted path -> range.")


class Resources(BaseModel):
    model_config = ConfigDict(extra="forbid")
    num_cpus: float = Field(
        1.0, gt=0, description="CPUs one run takes (PyBullet runs are single-threaded: 1)."
    )
    memory_mb: int | None = Field(
        None, gt=0, description="Memory one run needs, MB: Ray places no more runs on a node."
    )


AxisValues = list[Any] | dict[str, Any]


class SweepFile(BaseModel):
    """The keys of a sweep file (see the module's docstring)."""

    model_config = ConfigDict(extra="forbid")
    name: str | None = Field(None, description="Sweep name: sweeps/<name>/ (default: file name).")
    base: str = Field(description="The run config every run starts from, relative to this file.")
    set: dict[str, Any] = Field(default_factory=dict, description="Fixed overrides of all runs.")
    grid: dict[str, AxisValues] = Field(default_factory=dict, description="All combinations.")
    list: dict[str, AxisValues] = Field(default_factory=dict, description="Zipped axes.")
    random: RandomAxes | None = Field(None, description="Seeded random draws.")
    seeds: int | Sequence[int] | None = Field(
        None, description="Seeds of every point: N (0..N-1) or a list (default: the base's seed)."
    )
    resources: Resources = Field(default_factory=Resources, description="Per run, on Ray.")
    metrics: Sequence[str] = Field(
        default_factory=tuple, description="Results columns (fnmatch patterns) to summarise."
    )


# --------------------------------------------------------------------------- the plan


@dataclass(frozen=True)
class AxisValue:
    """One value of one axis: what the results table shows, and what the config gets."""

    label: Any
    value: Any
    origin: tuple[str, int]
    """The sweep file's line of this value (for errors)."""


@dataclass(frozen=True)
class RunSpec:
    """One run of a sweep: its point on the axes, its seed, and its validated config."""

    index: int
    point: int
    """Index of the point (the runs of one point differ only in their seed)."""
    values: Mapping[str, AxisValue]
    seed: int
    overrides: tuple[str, ...]
    config: RunConfig
    run_id: str

    def labels(self) -> dict[str, Any]:
        """Axis -> the value's label (the results table's swept columns)."""
        return {axis: v.label for axis, v in self.values.items()}

    def command(self, base: str) -> str:
        """The equivalent single run on the command line."""
        sets = " ".join(f"--set {shlex.quote(o)}" for o in self.overrides)
        return f"sparsectl run {shlex.quote(base)} {sets}".rstrip()


@dataclass
class Sweep:
    """A loaded sweep file: its axes and the validated runs they expand to."""

    name: str
    path: Path
    base: Path
    axes: dict[str, str]
    """Axis -> its kind (grid, list, random), in file order."""
    runs: list[RunSpec]
    resources: Resources
    metrics: tuple[str, ...]
    duplicates: int = 0
    """Points whose resolved config equals an earlier point's (run once)."""
    spec: dict[str, Any] = field(default_factory=dict)

    @property
    def points(self) -> int:
        return len({r.point for r in self.runs})

    def numeric_axes(self) -> list[str]:
        """Axes whose every label is a number (plotted as x); the others are categories."""
        return [
            a
            for a in self.axes
            if all(
                isinstance(r.values[a].label, int | float)
                and not isinstance(r.values[a].label, bool)
                for r in self.runs
            )
        ]


def run_id(run: RunConfig) -> str:
    """Content hash of a resolved config: the same config is the same run, wherever it is."""
    text = json.dumps(run.model_dump(mode="json"), sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(text.encode()).hexdigest()[:12]


def _inline(value: Any) -> str:
    """``value`` as a one-line YAML text that :func:`sparsectl.config.parse_override` reads
    back to the same value."""
    text = yaml.safe_dump(value, default_flow_style=True, width=1 << 30, sort_keys=False)
    return text.removesuffix("\n").removesuffix("\n...").strip()


def _axis_values(kind: str, axis: str, raw: AxisValues, where: Mapping) -> list[AxisValue]:
    shown, _ = where.get((kind, axis), ("", 0))
    if isinstance(raw, dict):
        items = [(label, value, (kind, axis, str(label))) for label, value in raw.items()]
    else:
        items = [(value, value, (kind, axis, str(i))) for i, value in enumerate(raw)]
    return [
        AxisValue(
            label
            if isinstance(label, str | int | float | bool) or label is None
            else _inline(label),
            value,
            where.get(key, where.get((kind, axis), (shown, 0))),
        )
        for label, value, key in items
    ]


def _draw(dist: Distribution, rng: np.random.Generator) -> Any:
    if isinstance(dist, Uniform):
        return float(rng.uniform(dist.uniform[0], dist.uniform[1]))
    if isinstance(dist, LogUniform):
        lo, hi = dist.log_uniform
        return float(math.exp(rng.uniform(math.log(lo), math.log(hi))))
    if isinstance(dist, IntRange):
        return int(rng.integers(dist.integer[0], dist.integer[1], endpoint=True))
    return dist.choice[int(rng.integers(len(dist.choice)))]


def _structure_problems(spec: SweepFile, where: Mapping, shown: str) -> list[Problem]:
    """What is wrong with the axes themselves (before any config is generated)."""
    problems = []
    seen: dict[str, str] = {}
    named: list[tuple[str, str]] = [(k, a) for k in ("grid", "list") for a in getattr(spec, k)]
    if spec.random is not None:
        named += [("random", a) for a in spec.random.axes]
    named += [("set", a) for a in spec.set]
    for kind, axis in named:
        key = (kind, axis) if kind != "random" else ("random", "axes", axis)
        file, line = where.get(key, (shown, 0))
        parts = axis.split(".")
        if not all(p.strip() for p in parts):
            problems.append(Problem(file, line, f"{kind}.{axis}", "is not a dotted config path"))
        elif parts[0] in ("seed", "name", "base_dir"):
            hint = "use `seeds:`" if parts[0] == "seed" else "it is the sweep's to set"
            problems.append(Problem(file, line, f"{kind}.{axis}", f"cannot be swept ({hint})"))
        elif axis in seen:
            problems.append(Problem(file, line, f"{kind}.{axis}", f"is also a {seen[axis]} axis"))
        seen[axis] = kind
    for kind in ("grid", "list"):
        for axis, values in getattr(spec, kind).items():
            if not values:
                file, line = where.get((kind, axis), (shown, 0))
                problems.append(Problem(file, line, f"{kind}.{axis}", "has no values"))
    lengths = {a: len(v) for a, v in spec.list.items()}
    if len(set(lengths.values())) > 1:
        first = next(iter(lengths))
        for axis, n in lengths.items():
            if n != lengths[first]:
                file, line = where.get(("list", axis), (shown, 0))
                msg = f"has {n} values but list axis {first!r} has {lengths[first]}"
                problems.append(Problem(file, line, f"list.{axis}", msg))
    if spec.random is not None:
        for axis, dist in spec.random.axes.items():
            file, line = where.get(("random", "axes", axis), (shown, 0))
            lo_hi = getattr(dist, "uniform", None) or getattr(dist, "log_uniform", None)
            lo_hi = lo_hi or getattr(dist, "integer", None)
            if lo_hi is not None and lo_hi[0] > lo_hi[1]:
                problems.append(Problem(file, line, f"random.{axis}", f"low > high: {lo_hi}"))
            if isinstance(dist, LogUniform) and dist.log_uniform[0] <= 0:
                problems.append(Problem(file, line, f"random.{axis}", "log_uniform needs low > 0"))
    return problems


def _points(spec: SweepFile, where: Mapping) -> list[dict[str, AxisValue]]:
    grid = [[(a, v) for v in _axis_values("grid", a, vals, where)] for a, vals in spec.grid.items()]
    grid_points = [dict(c) for c in itertools.product(*grid)]
    listed = {a: _axis_values("list", a, vals, where) for a, vals in spec.list.items()}
    n_list = len(next(iter(listed.values()))) if listed else 1
    list_points = [{a: vals[i] for a, vals in listed.items()} for i in range(n_list)]
    random_points: list[dict[str, AxisValue]] = [{}]
    if spec.random is not None:
        rng = np.random.default_rng(spec.random.seed)
        random_points = []
        for _ in range(spec.random.n):
            point = {}
            for axis, dist in spec.random.axes.items():
                drawn = _draw(dist, rng)
                label = round(drawn, 6) if isinstance(drawn, float) else drawn
                origin = where.get(("random", "axes", axis), ("", 0))
                point[axis] = AxisValue(label, drawn, origin)
            random_points.append(point)
    return [
        {**g, **li, **r} for g, li, r in itertools.product(grid_points, list_points, random_points)
    ]


def _seeds(spec: SweepFile, base: RunConfig) -> list[int]:
    if spec.seeds is None:
        return [base.seed]
    if isinstance(spec.seeds, int):
        return list(range(spec.seeds))
    return list(spec.seeds)


def _remap(
    problems: Iterable[Problem], origins: Mapping[str, tuple[str, AxisValue]]
) -> list[Problem]:
    """Problems caused by a generated ``--set`` are put at the sweep file's line of the value,
    naming the axis and the value; problems of the base config's own files, and of the command
    line's ``--set``, stay as they are."""
    out = []
    for p in problems:
        texts = (
            p.file.removeprefix("--set ").split(" --set ") if p.file.startswith("--set ") else []
        )
        causes = [(origins[t], t) for t in texts if t in origins]
        if not causes:
            out.append(p)
            continue
        (axis, value), _ = causes[0]
        what = f"value {value.label!r}"
        if len(causes) > 1:
            what += " (with " + ", ".join(t for _, t in causes[1:]) + ")"
        sub = f"{p.path}: " if p.path else ""
        out.append(Problem(*value.origin, axis, f"{what}: {sub}{p.message}"))
    return out


def load_sweep(
    path: str | Path,
    overrides: Sequence[str] = (),
    *,
    registry: Registry | None = None,
) -> Sweep:
    """Read a sweep file, expand its axes and validate every generated run config.

    ``overrides`` (``KEY=VALUE``, as ``sparsectl run --set``) apply to every run. Raises
    :class:`~sparsectl.config.ConfigError` with one line per problem (duplicates merged).
    """
    path = Path(path)
    shown = cfg._display(path.resolve())
    doc = cfg._read_yaml(path, shown)
    try:
        spec = SweepFile.model_validate(doc.data)
    except ValidationError as exc:
        raise ConfigError(cfg._problems_from(exc, (), doc, shown, SweepFile)) from None
    structure = _structure_problems(spec, doc.where, shown)
    if structure:
        raise ConfigError(structure)
    base = (path.resolve().parent / spec.base).resolve()
    if not base.is_file():
        line = doc.where.get(("base",), (shown, 0))[1]
        raise ConfigError([Problem(shown, line, "base", f"run config {spec.base!r} not found")])
    fixed: list[tuple[str, AxisValue | None, str]] = [
        (f"{k}={_inline(v)}", AxisValue(v, v, doc.where.get(("set", k), (shown, 0))), f"set.{k}")
        for k, v in spec.set.items()
    ]
    fixed += [(text, None, "--set") for text in overrides]  # the command line's: left as they are
    try:
        base_run = cfg.load(base, [t for t, _, _ in fixed], registry=registry)
    except ConfigError as exc:
        origins = {t: (w, v) for t, v, w in fixed if v is not None}
        raise ConfigError(list(dict.fromkeys(_remap(exc.problems, origins)))) from None
    seeds = _seeds(spec, base_run)
    seeds_at = doc.where.get(("seeds",), (shown, 0))
    axes = {a: k for k in ("grid", "list") for a in getattr(spec, k)}
    if spec.random is not None:
        axes.update({a: "random" for a in spec.random.axes})

    def depth(item: tuple[str, Any, str]) -> int:
        return item[0].partition("=")[0].count(".")

    problems: list[Problem] = []
    runs: list[RunSpec] = []
    ids: set[str] = set()
    duplicates = 0
    for point_index, point in enumerate(_points(spec, doc.where)):
        swept = [(f"{a}={_inline(v.value)}", v, f"{axes[a]}.{a}") for a, v in point.items()]
        ordered = sorted([*fixed, *swept], key=depth)  # stable: a section before its keys
        for seed in seeds:
            texts = [t for t, _, _ in ordered] + [f"seed={seed}"]
            origins = {t: (w, v) for t, v, w in ordered if v is not None}
            origins[f"seed={seed}"] = ("seeds", AxisValue(seed, seed, seeds_at))
            try:
                run = cfg.load(base, texts, registry=registry)
            except ConfigError as exc:
                problems += _remap(exc.problems, origins)
                continue
            rid = run_id(run)
            if rid in ids:
                duplicates += 1
                continue
            ids.add(rid)
            runs.append(RunSpec(len(runs), point_index, point, seed, tuple(texts), run, rid))
    if problems:
        unique = list(dict.fromkeys(problems))
        raise ConfigError(unique)
    name = spec.name or path.stem
    return Sweep(
        name=name,
        path=path.resolve(),
        base=base,
        axes=axes,
        runs=runs,
        resources=spec.resources,
        metrics=tuple(spec.metrics),
        duplicates=duplicates,
        spec=spec.model_dump(mode="json"),
    )
