"""Conformance kit for plugin authors, in the manner of scikit-learn's ``check_estimator``.

Run every check on your own plugin classes in your own test suite::

    from sparsectl.testing import parametrize_with_checks

    @parametrize_with_checks([MyCamera, (MyLoader, {"path": "tests/data/walk.c3d"})])
    def test_conformance(plugin, check):
        check(plugin)

or all at once (raises AssertionError listing each failed check)::

    check_plugin(MyCamera, expected_failed_checks={"check_light_import": "needs cv2 at import"})

A case is a plugin class, or ``(cls, config_mapping)`` when the default config cannot build
(a loader that needs a file). Checks are generators of named callables (:func:`yield_checks`),
so test ids read ``my-camera-check_close_twice``. Expected failures are declared with a reason;
they are marked ``xfail`` under pytest and reported if they unexpectedly pass.
"""

from __future__ import annotations

import contextlib
import functools
import io
import json
import subprocess
import sys
import tokenize
import typing
import warnings
from collections.abc import Callable, Iterable, Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from sparsectl.plugin import (
    FAMILIES,
    Dataset,
    Embedder,
    GraspPlanner,
    InputDevice,
    Perception,
    Plugin,
    PluginConfig,
    Robot,
    plugin_name,
)
from sparsectl.types import Event, ObjectEstimate, PoseSequence

__all__ = [
    "HEAVY_MODULES",
    "PluginCase",
    "check_plugin",
    "heavy_imports",
    "parametrize_with_checks",
    "recorded_rows",
    "run_config",
    "yield_checks",
]

HEAVY_MODULES = (
    "pybullet",
    "rerun",
    "sklearn",
    "matplotlib",
    "torch",
    "ezc3d",
    "filterpy",
    "qpsolvers",
    "clarabel",
    "cv2",
)
"""Top-level packages that importing a plugin's entry point must not pull in."""


@dataclass(frozen=True)
class PluginCase:
    """A plugin class with the config its checks build it from (default: the Config defaults)
    and, for the checks that drive it, what it needs from a run.

    ``context`` maps context names (``robot``, ``input``, ``embedder``, ``data``, ...) to
    factories called afresh for every run of a check; plugins among the results are opened
    before the plugin under test and closed after it. Without a ``robot`` the driving checks
    use the kit's :class:`~sparsectl.testing.doubles.PointRobot`.
    """

    cls: type[Plugin[Any]]
    config: Mapping[str, Any] = field(default_factory=dict)
    context: Mapping[str, Callable[[], Any]] = field(default_factory=dict)

    def make_context(self) -> dict[str, Any]:
        """Fresh context objects, plugins opened (robots reset with seed 0)."""
        out: dict[str, Any] = {}
        for key, factory in self.context.items():
            obj = factory()
            if isinstance(obj, Plugin):
                obj.open()
                if isinstance(obj, Robot):
                    obj.reset(0)
            out[key] = obj
        return out

    @property
    def name(self) -> str:
        return plugin_name(self.cls)

    def model(self) -> PluginConfig:
        return self.cls.Config.model_validate({"type": self.name, **self.config})

    def build(self, **context: Any) -> Plugin[Any]:
        """The plugin built from the case's config with seed 0 (and ``context``, as the
        pipeline hands it down: ``data``, ``embedder``, ``robot``, ...)."""
        from sparsectl.recording import NullRecorder

        return self.cls.from_config(
            self.model(), rng=np.random.default_rng(0), recorder=NullRecorder(), **context
        )

    def __str__(self) -> str:
        return self.name


def _as_case(item: Any) -> PluginCase:
    if isinstance(item, PluginCase):
        return item
    if isinstance(item, tuple) and len(item) in (2, 3):
        return PluginCase(item[0], dict(item[1]), dict(item[2]) if len(item) == 3 else {})
    if isinstance(item, type) and issubclass(item, Plugin):
        return PluginCase(item)
    raise TypeError(f"expected a plugin class or (class, config), got {item!r}")


def _family(cls: type) -> type[Plugin[Any]]:
    for base in FAMILIES.values():
        if issubclass(cls, base):
            return base
    raise AssertionError(
        f"{cls.__qualname__} subclasses no plugin family "
        f"(one of {', '.join(b.__name__ for b in FAMILIES.values())})"
    )


# --------------------------------------------------------------------------- common checks


def check_name_declared_once(case: PluginCase) -> None:
    """The name is declared in ``Config.type`` only, and no other plugin of the family has it."""
    import inspect

    name = plugin_name(case.cls)  # raises with the fix when the declaration is malformed
    if "name" in vars(case.cls):
        raise AssertionError(f"{case.cls.__qualname__} overrides name(); declare it in Config.type")
    try:
        source = inspect.getsource(case.cls)
    except (OSError, TypeError):
        source = ""
    quoted = 0
    for tok in tokenize.generate_tokens(io.StringIO(source).readline):
        if tok.type == tokenize.STRING:
            try:
                value = __import__("ast").literal_eval(tok.string)
            except (ValueError, SyntaxError):
                continue
            quoted += value == name
    if quoted > 2:  # Literal["x"] = "x" is the one declaration
        raise AssertionError(
            f"the name {name!r} is written {quoted} times in {case.cls.__qualname__}; "
            "write it once, in `type: Literal[...]`, and use self.name() elsewhere"
        )
    from sparsectl.registry import registry

    family = _family(case.cls)
    for info in registry.discover(family.group):
        if info.name == name and info.cls is not None and info.cls is not case.cls:
            raise AssertionError(
                f"{name!r} is already registered in {family.group} by {info.distribution} "
                f"({info.value})"
            )


def check_fields_described(case: PluginCase) -> None:
    """Every config field has a description (editors and `sparsectl schema` show it)."""
    missing = [
        key
        for key, info in case.cls.Config.model_fields.items()
        if key != "type" and not (info.description and info.description.strip())
    ]
    if missing:
        raise AssertionError(
            f"{case.cls.__qualname__}.Config fields without a description: {', '.join(missing)}; "
            "add Field(description=...)"
        )


def check_config_yaml_round_trip(case: PluginCase) -> None:
    """YAML -> model -> dump -> YAML -> model gives the same config."""
    import yaml

    model = case.model()
    text = yaml.safe_dump(model.model_dump(mode="json"), sort_keys=False)
    again = case.cls.Config.model_validate(yaml.safe_load(text))
    if again != model:
        raise AssertionError(f"{case.name}: config changed through YAML:\n{model!r}\n!=\n{again!r}")


def check_config_rejects_unknown_keys(case: PluginCase) -> None:
    """A misspelled key is an error, not silently ignored."""
    from pydantic import ValidationError

    data = {**case.model().model_dump(mode="json"), "no_such_field_xyz": 1}
    try:
        case.cls.Config.model_validate(data)
    except ValidationError as exc:
        if not any(e["type"] == "extra_forbidden" for e in exc.errors()):
            raise AssertionError(
                f"{case.name}: unknown key rejected for another reason: {exc}"
            ) from exc
        return
    raise AssertionError(
        f"{case.name}: Config accepted an unknown key; keep model_config extra='forbid'"
    )


def check_default_builds(case: PluginCase) -> None:
    """The (default or given) config builds an instance whose config is that config."""
    obj = case.build()
    try:
        if not isinstance(obj, case.cls):
            raise AssertionError(f"from_config returned {type(obj).__name__}, not {case.cls}")
        if obj.config != case.model():
            raise AssertionError(f"{case.name}: built with {case.model()!r}, has {obj.config!r}")
    finally:
        obj.close()


def heavy_imports(code: str) -> list[str]:
    """Run ``code`` in a fresh interpreter; the :data:`HEAVY_MODULES` it left imported.

    Raises RuntimeError with the interpreter's stderr when the code fails.
    """
    probe = (
        code
        + "\nimport json as _json, sys as _sys\n"
        + "print(_json.dumps(sorted({m.split('.')[0] for m in _sys.modules} & "
        + f"{set(HEAVY_MODULES)!r})))\n"
    )
    out = subprocess.run(
        [sys.executable, "-c", probe], capture_output=True, text=True, timeout=120, check=False
    )
    if out.returncode:
        raise RuntimeError(out.stderr.strip())
    return list(json.loads(out.stdout.strip().splitlines()[-1]))


def recorded_rows(rrd: str | Path) -> dict[str, int]:
    """Entity path -> number of rows in a ``.rrd`` recording (its data store, not the
    blueprint): what tests of plugins that log assert on."""
    from rerun.chunk import RrdReader

    rows: dict[str, int] = {}
    for chunk in RrdReader(str(rrd)).stream().to_chunks():
        path = str(chunk.entity_path)
        rows[path] = rows.get(path, 0) + chunk.num_rows
    return rows


def check_light_import(case: PluginCase) -> None:
    """Importing the plugin's module imports none of :data:`HEAVY_MODULES` (fresh interpreter)."""
    import inspect

    module = case.cls.__module__
    try:
        path = inspect.getfile(case.cls)
    except TypeError:
        path = ""
    # Test modules (pytest's importlib mode) are not importable by name: load those by file.
    code = (
        "import importlib, importlib.util, json, sys\n"
        "try:\n"
        f"    importlib.import_module({module!r})\n"
        "except ModuleNotFoundError:\n"
        f"    spec = importlib.util.spec_from_file_location({module!r}, {path!r})\n"
        "    mod = importlib.util.module_from_spec(spec)\n"
        f"    sys.modules[{module!r}] = mod\n"
        "    spec.loader.exec_module(mod)\n"
    )
    try:
        heavy = heavy_imports(code)
    except RuntimeError as exc:
        raise AssertionError(f"importing {module} failed:\n{exc}") from None
    if heavy:
        raise AssertionError(
            f"importing {module} imports {', '.join(heavy)}; import them inside the methods "
            "that need them, so that listing plugins and validating configs stay fast"
        )


_IO_EVENTS = {"open", "socket.__new__", "socket.bind", "socket.connect", "subprocess.Popen"}
_CODE_SUFFIXES = (".py", ".pyc", ".so", ".pth", ".pyd", "__pycache__")


class _IOWatch:
    """Records file/socket/process audit events while active (audit hooks cannot be removed,
    so one hook is installed once and switched on and off)."""

    active = False
    seen: list[str] = []  # class-level: one hook serves the process

    @classmethod
    def hook(cls, event: str, args: tuple[Any, ...]) -> None:
        if not cls.active or event not in _IO_EVENTS:
            return
        if event == "open":
            path = str(args[0]) if args else ""
            if path.endswith(_CODE_SUFFIXES) or path.isdigit():
                return  # imports read code; an int is an fd already opened
            cls.seen.append(f"open({path!r})")
        else:
            cls.seen.append(event)


@functools.cache
def _install_io_hook() -> None:
    sys.addaudithook(_IOWatch.hook)


def check_init_does_no_io(case: PluginCase) -> None:
    """``__init__``/``from_config`` open no file, socket or process (that is ``open()``'s job)."""
    _install_io_hook()
    model = case.model()  # validation may read nothing either, but is not __init__'s concern
    _IOWatch.seen = []
    _IOWatch.active = True
    try:
        obj = case.build()
    finally:
        _IOWatch.active = False
    obj.close()
    if _IOWatch.seen:
        raise AssertionError(
            f"{case.name}: building from {model!r} did I/O: {', '.join(_IOWatch.seen[:5])}; "
            "move it to open()"
        )


def check_close_twice(case: PluginCase) -> None:
    """``close()`` is safe without ``open()``, and twice after it."""
    obj = case.build()
    obj.close()
    obj.close()
    obj = case.build()
    try:
        obj.open()
    except Exception:  # noqa: BLE001 - open may need context (a robot); close must still be safe
        pass
    obj.close()
    obj.close()


# --------------------------------------------------------------------------- family checks


def check_input_declares_events(case: PluginCase) -> None:
    """An input device lists the event types it produces (validated against planners)."""
    produces = getattr(case.cls, "produces", ())
    if not produces or not all(isinstance(e, type) and issubclass(e, Event) for e in produces):
        raise AssertionError(
            f"{case.name}.produces must be a non-empty tuple of sparsectl.types.Event subclasses, "
            f"got {produces!r}"
        )


def check_planner_declares_wiring(case: PluginCase) -> None:
    """A planner lists the events it consumes and the slots and robot capabilities it
    requires, with known names."""
    consumes = getattr(case.cls, "consumes", ())
    if not all(isinstance(e, type) and issubclass(e, Event) for e in consumes):
        raise AssertionError(f"{case.name}.consumes holds non-Event types: {consumes!r}")
    from sparsectl.capabilities import CAPABILITIES

    known = {*FAMILIES, *CAPABILITIES}
    unknown = [s for s in getattr(case.cls, "requires", ()) if s not in known]
    if unknown:
        raise AssertionError(
            f"{case.name}.requires names unknown slots or capabilities {unknown} "
            f"(known: {', '.join(sorted(known))})"
        )


def check_embedder_sklearn_conventions(case: PluginCase) -> None:
    """Parameters are the Config fields, ``clone`` keeps them, ``set_params`` rejects typos."""
    from sklearn.base import clone

    obj = case.build()
    assert isinstance(obj, Embedder)
    params = obj.get_params()
    fields = set(case.cls.Config.model_fields) - {"type"}
    if set(params) != fields:
        raise AssertionError(
            f"{case.name}: __init__ parameters {sorted(params)} differ from Config fields "
            f"{sorted(fields)}"
        )
    twin = clone(obj)
    if twin.get_params() != params or twin.config != obj.config:
        raise AssertionError(f"{case.name}: sklearn.clone changed the parameters")
    try:
        obj.set_params(no_such_param_xyz=1)
    except ValueError:
        pass
    else:
        raise AssertionError(f"{case.name}: set_params accepted an unknown parameter")


def check_embedder_fits_a_curve(case: PluginCase) -> None:
    """Fitting a smooth 3-D curve gives an N x 2 embedding and maps both ways with right shapes."""
    t = np.linspace(0.0, 3.0 * np.pi, 120)
    rng = np.random.default_rng(0)
    X = np.c_[np.cos(t), np.sin(t), 0.3 * t] + 1e-3 * rng.standard_normal((t.size, 3))
    obj = case.build()
    assert isinstance(obj, Embedder)
    if obj.fit(X, times=t / 100.0) is not obj:
        raise AssertionError(f"{case.name}.fit must return self")
    emb = np.asarray(getattr(obj, "embedding_", None), dtype=float)
    if emb.shape != (t.size, 2) or not np.all(np.isfinite(emb)):
        raise AssertionError(f"{case.name}: embedding_ has shape {emb.shape} or non-finite values")
    z = obj.to_control(X[:5])
    pose = obj.to_pose(emb[:5])
    if np.shape(z) != (5, 2) or np.shape(pose) != (5, 3):
        raise AssertionError(
            f"{case.name}: to_control -> {np.shape(z)} (want (5, 2)), "
            f"to_pose -> {np.shape(pose)} (want (5, 3))"
        )
    if np.shape(obj.to_pose(emb[0])) != (3,):
        raise AssertionError(f"{case.name}: to_pose of one point (2,) must give (D,)")


def check_dataset_loads(case: PluginCase) -> None:
    """``load()`` returns a consistent PoseSequence: shapes agree, times increase."""
    obj = case.build()
    try:
        obj.open()
        data = typing.cast(Dataset[Any], obj).load()
    finally:
        obj.close()
    if not isinstance(data, PoseSequence):
        raise AssertionError(f"{case.name}.load returned {type(data).__name__}, not PoseSequence")
    n = data.poses.shape[0]
    if data.poses.ndim != 2 or data.times.shape != (n,):
        raise AssertionError(f"{case.name}: poses {data.poses.shape} vs times {data.times.shape}")
    if data.mask is not None and data.mask.shape[0] != n:
        raise AssertionError(f"{case.name}: mask has {data.mask.shape[0]} rows for {n} frames")
    if n > 1 and not np.all(np.diff(data.times) > 0):
        raise AssertionError(f"{case.name}: times must increase strictly")


def check_robot_state(case: PluginCase) -> None:
    """After ``open`` and ``reset``, the state, joint names and limits agree in size."""
    obj = case.build()
    assert isinstance(obj, Robot)
    try:
        obj.open()
        obj.reset(0)
        names = obj.joint_names
        limits = np.asarray(obj.joint_limits)
        state = obj.state()
    finally:
        obj.close()
    n = len(names)
    if limits.shape != (n, 2) or not np.all(limits[:, 0] <= limits[:, 1]):
        raise AssertionError(f"{case.name}: joint_limits {limits.shape} for {n} joints, or lo > hi")
    if np.shape(state.q) != (n,) or np.shape(state.qd) != (n,):
        raise AssertionError(f"{case.name}: state q {np.shape(state.q)} for {n} joints")


# --------------------------------------------------------------------------- determinism


def _differences(a: Any, b: Any, where: str = "") -> Iterator[str]:
    """Where two outputs differ, exactly (NaN equals NaN; arrays compare bit for bit)."""
    import dataclasses

    if dataclasses.is_dataclass(a) and not isinstance(a, type):
        if type(a) is not type(b):
            yield f"{where or 'value'}: {type(a).__name__} vs {type(b).__name__}"
            return
        for f in dataclasses.fields(a):
            yield from _differences(getattr(a, f.name), getattr(b, f.name), f"{where}.{f.name}")
    elif hasattr(a, "tocsr") and hasattr(b, "tocsr"):  # scipy sparse (a neighbourhood graph)
        x, y = a.tocsr(), b.tocsr()
        if x.shape != y.shape or (x != y).nnz:
            yield f"{where or 'sparse matrix'}: sparse matrices differ"
    elif isinstance(a, np.ndarray | np.generic) or isinstance(b, np.ndarray | np.generic):
        x, y = np.asarray(a), np.asarray(b)
        same = x.shape == y.shape and (
            np.array_equal(x, y, equal_nan=True)
            if x.dtype.kind in "fc" and y.dtype.kind in "fc"
            else np.array_equal(x, y)
        )
        if not same:
            yield f"{where or 'array'}: arrays differ"
    elif isinstance(a, Mapping) and isinstance(b, Mapping):
        if set(a) != set(b):
            yield f"{where or 'mapping'}: keys {sorted(map(str, set(a) ^ set(b)))} differ"
        for k in a:
            if k in b:
                yield from _differences(a[k], b[k], f"{where}[{k!r}]")
    elif isinstance(a, list | tuple) and isinstance(b, list | tuple):
        if len(a) != len(b):
            yield f"{where or 'sequence'}: {len(a)} vs {len(b)} items"
        for i, (x, y) in enumerate(zip(a, b, strict=False)):
            yield from _differences(x, y, f"{where}[{i}]")
    elif isinstance(a, float) and isinstance(b, float) and np.isnan(a) and np.isnan(b):
        return
    elif a != b:
        yield f"{where or 'value'}: {a!r} vs {b!r}"


def _assert_same(case: PluginCase, what: str, a: Any, b: Any) -> None:
    diffs = list(_differences(a, b))
    if diffs:
        raise AssertionError(
            f"{case.name}: {what} differ between two runs with one seed ({'; '.join(diffs[:3])}"
            f"{'; ...' if len(diffs) > 3 else ''}). Draw every random number from self.rng "
            "(numpy's seeded Generator; ARPACK's v0, sklearn's random_state and shuffles "
            "included) and never from the wall clock or an unseeded generator"
        )


def _curve(n: int = 120) -> tuple[np.ndarray, np.ndarray]:
    t = np.linspace(0.0, 3.0 * np.pi, n)
    rng = np.random.default_rng(0)
    X = np.c_[np.cos(t), np.sin(t), 0.3 * t] + 1e-3 * rng.standard_normal((t.size, 3))
    return X, t / 100.0


def _embedder_outputs(obj: Embedder[Any], X: np.ndarray) -> dict[str, Any]:
    emb = np.asarray(getattr(obj, "embedding_", np.zeros((0, 2))))
    return {
        "embedding_": emb,
        "to_control": np.asarray(obj.to_control(X[::7])),
        "to_pose": np.asarray(obj.to_pose(emb[::7])),
    }


def check_embedder_same_seed_same_fit(case: PluginCase) -> None:
    """Two fits with one seed give bit-identical embeddings and maps."""
    X, t = _curve()
    runs = []
    for _ in range(2):
        obj = typing.cast(Embedder[Any], case.build())
        obj.fit(X, times=t)
        runs.append(_embedder_outputs(obj, X))
    _assert_same(case, "fitted embeddings", *runs)


def check_embedder_save_load_round_trip(case: PluginCase) -> None:
    """``save`` then ``load`` gives a model with the same embedding and maps, bit for bit
    (what the fit cache and the run folder rely on)."""
    import tempfile

    X, t = _curve()
    obj = typing.cast(Embedder[Any], case.build())
    obj.fit(X, times=t)
    with tempfile.TemporaryDirectory() as tmp:
        path = str(Path(tmp) / "model.npz")
        try:
            obj.save(path)
            back = type(obj).load(path)
        except Exception as exc:
            raise AssertionError(
                f"{case.name}: save/load failed ({type(exc).__name__}: {exc}); override "
                "_fitted_state/_restore_state for fitted attributes that are not arrays or "
                "JSON scalars"
            ) from exc
    diffs = list(_differences(_embedder_outputs(obj, X), _embedder_outputs(back, X)))
    if diffs:
        raise AssertionError(
            f"{case.name}: the loaded model differs from the saved one ({'; '.join(diffs[:3])}); "
            "save every fitted attribute the maps use"
        )


def check_dataset_same_seed_same_data(case: PluginCase) -> None:
    """Two loads with one seed give identical sequences."""
    runs = []
    for _ in range(2):
        obj = case.build()
        try:
            obj.open()
            runs.append(typing.cast(Dataset[Any], obj).load())
        finally:
            obj.close()
    _assert_same(case, "loaded sequences", *runs)


_TICKS = 40
_DT = 0.01


@contextlib.contextmanager
def _calling(case: PluginCase, call: str) -> Iterator[None]:
    """An exception from the plugin's code becomes a failure naming the plugin and the call
    (a kit failure that points into the kit's doubles would send the author the wrong way)."""
    try:
        yield
    except AssertionError:
        raise
    except Exception as exc:
        raise AssertionError(f"{case.name}: {call} raised {type(exc).__name__}: {exc}") from exc


def _check_events(case: PluginCase, got: Sequence[Any], t: float) -> None:
    """Each event is one of the input's declared types, with a finite time not after ``t``."""
    declared = tuple(getattr(case.cls, "produces", ()))
    names = ", ".join(c.__name__ for c in declared) or "nothing"
    for event in got:
        if not isinstance(event, Event):
            raise AssertionError(
                f"{case.name}: poll({t:g}) returned a {type(event).__name__}; an input emits "
                "sparsectl.types events (CursorEvent, HandFrameEvent, GestureEvent, DecisionEvent)"
            )
        if not isinstance(event, declared):
            raise AssertionError(
                f"{case.name}: poll({t:g}) emitted a {type(event).__name__}, which it does not "
                f"declare (produces = {names}); add it to `produces` so that validation can "
                "check the planner consumes it, or stop emitting it"
            )
        if not (np.isfinite(event.t) and event.t <= t + 1e-9):
            raise AssertionError(
                f"{case.name}: poll({t:g}) emitted an event at t = {event.t!r}; an event's t is "
                "the simulated time it happened, finite and not after the poll's t"
            )


def _check_command(case: PluginCase, cmd: Any, robot: Any, tick: int) -> None:
    """None, or a RobotCommand whose joint targets fit the robot's joints and limits."""
    from sparsectl.types import RobotCommand

    if cmd is None:
        return
    if not isinstance(cmd, RobotCommand):
        raise AssertionError(
            f"{case.name}: step() at tick {tick} returned a {type(cmd).__name__}; return a "
            "sparsectl.types.RobotCommand (joint_targets, wrist, gripper) or None"
        )
    if cmd.joint_targets is None:
        return
    q = np.asarray(cmd.joint_targets, dtype=float)
    lim = np.asarray(robot.joint_limits, dtype=float)
    if q.shape != (len(lim),):
        raise AssertionError(
            f"{case.name}: step() at tick {tick} sent joint_targets of shape {q.shape} to a "
            f"robot with {len(lim)} joints; send one target per robot.joint_names entry"
        )
    if not np.all(np.isfinite(q)):
        raise AssertionError(f"{case.name}: step() at tick {tick} sent non-finite joint targets")
    bad = np.flatnonzero((q < lim[:, 0] - 1e-9) | (q > lim[:, 1] + 1e-9))
    if bad.size:
        names = list(robot.joint_names)
        j = int(bad[0])
        raise AssertionError(
            f"{case.name}: step() at tick {tick} sent {names[j]} = {q[j]:.6g}, outside the "
            f"robot's limits [{lim[j, 0]:.6g}, {lim[j, 1]:.6g}] ({bad.size} joint(s) out); clip "
            "to robot.joint_limits"
        )


def _check_state(case: PluginCase, st: Any, n: int, t_prev: float) -> float:
    """A RobotState with (n,) finite q and qd and a time that does not go back."""
    from sparsectl.types import RobotState

    if not isinstance(st, RobotState):
        raise AssertionError(
            f"{case.name}: state() returned a {type(st).__name__}; return a "
            "sparsectl.types.RobotState(t, q, qd, contacts)"
        )
    for what in ("q", "qd"):
        v = np.asarray(getattr(st, what), dtype=float)
        if v.shape != (n,) or not np.all(np.isfinite(v)):
            raise AssertionError(
                f"{case.name}: state().{what} has shape {v.shape} (finite: "
                f"{bool(np.all(np.isfinite(v)))}); it must be ({n},) finite values, one per "
                "joint_names entry"
            )
    if not (np.isfinite(st.t) and st.t >= t_prev):
        raise AssertionError(f"{case.name}: state().t went from {t_prev} to {st.t}")
    return float(st.t)


def _input_context() -> dict[str, Any]:
    """What an input may need from a run: a dataset (the kit's curve) and a fitted embedder."""
    from sparsectl.testing.doubles import PCA2D, CurveDataset

    data = CurveDataset({"frames": 120}).load()
    embedder = PCA2D().fit(data.poses, times=data.times)
    return {"data": data, "embedder": embedder}


def check_input_same_seed_same_events(case: PluginCase) -> None:
    """Opened with the kit's dataset and fitted embedder in its context and polled for 40
    ticks twice with one seed, an input emits the same events (an input that cannot open
    there, a window or a file it needs, declares this check as an expected failure with the
    reason)."""
    from sparsectl.plugin import Tick

    runs = []
    for _ in range(2):
        ctx = {**_input_context(), **case.make_context()}
        obj = typing.cast(InputDevice[Any], case.build(**ctx))
        events: list[Any] = []
        try:
            with _calling(case, "open()"):
                obj.open()
            for i in range(_TICKS):
                with _calling(case, f"poll({i * _DT:g})"):
                    got = list(obj.poll(i * _DT))
                _check_events(case, got, i * _DT)
                events.append(got)
                with _calling(case, "feedback()"):
                    obj.feedback(Tick(index=i, t=i * _DT, dt=_DT, events=got))
        finally:
            obj.close()
            _close_all(ctx.values())
        runs.append(events)
    _assert_same(case, "polled events", *runs)


def check_robot_same_seed_same_motion(case: PluginCase) -> None:
    """Reset with one seed and driven by the same commands twice, a robot reports the same
    states (its physics is deterministic for a seed)."""
    from sparsectl.types import RobotCommand

    runs = []
    for _ in range(2):
        obj = typing.cast(Robot[Any], case.build())
        states = []
        try:
            with _calling(case, "open()"):
                obj.open()
            with _calling(case, "reset(0)"):
                obj.reset(0)
            n = len(obj.joint_names)
            lim = np.asarray(obj.joint_limits, dtype=float)
            if lim.shape != (n, 2):
                raise AssertionError(
                    f"{case.name}: joint_limits has shape {lim.shape}; it must be ({n}, 2), "
                    "lower and upper limit per joint_names entry"
                )
            lo = np.where(np.isfinite(lim[:, 0]), lim[:, 0], -1.0)
            hi = np.where(np.isfinite(lim[:, 1]), lim[:, 1], 1.0)
            with _calling(case, "apply(RobotCommand(joint_targets=...))"):
                obj.apply(RobotCommand(joint_targets=lo + 0.3 * (hi - lo)))
            t_prev = -np.inf
            for _ in range(10):
                with _calling(case, f"step({_DT})"):
                    obj.step(_DT)
                with _calling(case, "state()"):
                    st = obj.state()
                t_prev = _check_state(case, st, n, t_prev)
                states.append((np.asarray(st.q), np.asarray(st.qd)))
        finally:
            obj.close()
        runs.append(states)
    _assert_same(case, "robot states", *runs)


def _close_all(objs: Iterable[Any]) -> None:
    for obj in objs:
        if isinstance(obj, Plugin):
            obj.close()


def check_planner_same_seed_same_commands(case: PluginCase) -> None:
    """Driven for 40 ticks twice with one seed (the case's robot and input, or the kit's point
    robot and a sweeping cursor, or decisions cycling 'power' and 'open'), a planner sends the
    same commands."""
    from sparsectl.plugin import Tick
    from sparsectl.testing.doubles import DecisionCycle, PointRobot, SweepCursor
    from sparsectl.types import CursorEvent, DecisionEvent

    runs = []
    for _ in range(2):
        ctx = case.make_context()
        own: list[Any] = []
        if "robot" not in ctx:
            ctx["robot"] = PointRobot().open()
            ctx["robot"].reset(0)
            own.append(ctx["robot"])
        consumes = getattr(case.cls, "consumes", ())
        if "input" not in ctx and any(issubclass(CursorEvent, c) for c in consumes):
            ctx["input"] = SweepCursor(rng=np.random.default_rng(0)).open()
            own.append(ctx["input"])
        elif "input" not in ctx and any(issubclass(DecisionEvent, c) for c in consumes):
            ctx["input"] = DecisionCycle(rng=np.random.default_rng(0)).open()
            own.append(ctx["input"])
        robot, source = ctx["robot"], ctx.get("input")
        planner = typing.cast(GraspPlanner[Any], case.build(**ctx))
        commands: list[Any] = []
        try:
            with _calling(case, "open()"):
                planner.open()
            for i in range(_TICKS):
                t = i * _DT
                events = list(source.poll(t)) if source is not None else []
                tick = Tick(index=i, t=t, dt=_DT, events=events, state=robot.state())
                with _calling(case, f"step() at tick {i}"):
                    cmd = planner.step(tick)
                _check_command(case, cmd, robot, i)
                commands.append(cmd)
                if cmd is not None:
                    robot.apply(cmd)
                robot.step(_DT)
        finally:
            planner.close()
            _close_all([*own, *(v for k, v in ctx.items() if v not in own)])
        runs.append(commands)
    if all(c is None for c in runs[0]):
        raise AssertionError(
            f"{case.name}: no command in {_TICKS} ticks, so there is nothing to compare; give "
            "the case a context it acts in (PluginCase(cls, config, context={'robot': ...}))"
        )
    _assert_same(case, "planned commands", *runs)


def check_perception_same_seed_same_estimates(case: PluginCase) -> None:
    """Two runs with one seed (in the case's robot's scene, or standalone) give the same
    object estimates."""
    runs = []
    for _ in range(2):
        ctx = case.make_context()
        obj = typing.cast(Any, case.build(**ctx))
        estimates: list[Any] = []
        try:
            with _calling(case, "open()"):
                obj.open()
            for i in range(3):
                with _calling(case, f"estimate({i * 0.1:g})"):
                    got = list(obj.estimate(i * 0.1))
                for est in got:
                    if not isinstance(est, ObjectEstimate):
                        raise AssertionError(
                            f"{case.name}: estimate() returned a {type(est).__name__}; return "
                            "sparsectl.types.ObjectEstimate(name, pose, confidence) items"
                        )
                estimates.append(got)
        finally:
            obj.close()
            _close_all(ctx.values())
        runs.append(estimates)
    _assert_same(case, "object estimates", *runs)


_COMMON: tuple[Callable[[PluginCase], None], ...] = (
    check_name_declared_once,
    check_fields_described,
    check_config_yaml_round_trip,
    check_config_rejects_unknown_keys,
    check_default_builds,
    check_light_import,
    check_init_does_no_io,
    check_close_twice,
)

_PER_FAMILY: dict[type, tuple[Callable[[PluginCase], None], ...]] = {
    InputDevice: (check_input_declares_events, check_input_same_seed_same_events),
    GraspPlanner: (check_planner_declares_wiring, check_planner_same_seed_same_commands),
    Perception: (check_perception_same_seed_same_estimates,),
    Embedder: (
        check_embedder_sklearn_conventions,
        check_embedder_fits_a_curve,
        check_embedder_same_seed_same_fit,
        check_embedder_save_load_round_trip,
    ),
    Dataset: (check_dataset_loads, check_dataset_same_seed_same_data),
    Robot: (check_robot_state, check_robot_same_seed_same_motion),
}


def yield_checks(item: Any) -> Iterator[Callable[[Any], None]]:
    """The checks that apply to a plugin class, common ones first, each named ``check_*``."""
    case = _as_case(item)
    family = _family(case.cls)
    yield from _COMMON
    yield from _PER_FAMILY.get(family, ())


def check_plugin(item: Any, expected_failed_checks: Mapping[str, str] | None = None) -> None:
    """Run every check on a plugin; raise AssertionError listing the ones that failed.

    Parameters
    ----------
    item : a plugin class, or ``(cls, config_mapping)``.
    expected_failed_checks : check name -> reason, for checks known not to apply.
    """
    case = _as_case(item)
    expected = dict(expected_failed_checks or {})
    failures: list[str] = []
    for check in yield_checks(case):
        try:
            check(case)
        except Exception as exc:  # noqa: BLE001 - collect every failure, not only the first
            if check.__name__ not in expected:
                failures.append(f"{check.__name__}: {exc}")
        else:
            if check.__name__ in expected:
                warnings.warn(
                    f"{case.name}: {check.__name__} passed but is declared as expected to fail "
                    f"({expected[check.__name__]}); remove the declaration",
                    stacklevel=2,
                )
    if failures:
        raise AssertionError(f"{case.name} fails {len(failures)} check(s):\n" + "\n".join(failures))


def parametrize_with_checks(
    items: Iterable[Any],
    *,
    expected_failed_checks: Callable[[type], Mapping[str, str]] | None = None,
) -> Any:
    """pytest decorator: one test per (plugin, check), ids like ``pca-check_close_twice``.

    The test function takes ``plugin`` and ``check`` and calls ``check(plugin)``.
    ``expected_failed_checks(cls)`` returns {check name: reason}; those are marked xfail.
    """
    import pytest

    params = []
    for item in items:
        case = _as_case(item)
        expected = dict(expected_failed_checks(case.cls)) if expected_failed_checks else {}
        for check in yield_checks(case):
            marks = []
            if check.__name__ in expected:
                marks.append(pytest.mark.xfail(reason=expected[check.__name__], strict=False))
            ident = f"{case.name}-{check.__name__}"
            params.append(pytest.param(case, check, id=ident, marks=marks))
    return pytest.mark.parametrize("plugin, check", params)


def run_config(
    doc: Mapping[str, Any], *classes: type[Plugin[Any]], run_dir: str | Path | None = None
) -> Any:
    """Validate a config mapping and run it, with ``classes`` (the plugins under test) beside
    the installed plugins and the kit's doubles: a plugin in a real loop, from a test.

    Returns the :class:`~sparsectl.pipeline.RunResult` (``status``, ``exit_code``,
    ``metrics``: what ``metrics.json`` holds). Raises :class:`~sparsectl.config.ConfigError`
    for a config that does not validate. ``run_dir`` (default: none) keeps the run folder
    (``metrics.json``, ``recording.rrd``)::

        result = run_config(
            {"loop": {"duration_s": 2}, "input": {"type": "my-keys"},
             "robot": {"type": "dlr-hit-hand"}, "grasp": {"type": "my-planner"}},
            MyKeys, MyPlanner,
        )
        assert result.status == "ok", result.metrics.get("error")
    """
    from sparsectl import config
    from sparsectl.pipeline import execute
    from sparsectl.testing.doubles import registry_with

    reg = registry_with(*classes)
    run = config.validate(doc, source="<run_config>", registry=reg)
    return execute(run, Path(run_dir) if run_dir is not None else None, registry=reg)
