"""Base classes of the plugin families, each generic over its pydantic `Config`.

A plugin is a subclass of its family's base with a nested ``Config(PluginConfig)`` whose field
``type: Literal["the-name"] = "the-name"`` is the one place its name is written. The registry
reads the name from there; the YAML ``type:`` key selects it.

Invariants every plugin keeps (checked by :mod:`sparsectl.testing`):

- ``__init__`` only stores the config and the context: no files, sockets, windows or physics.
  Resources are acquired in :meth:`Plugin.open` and released in :meth:`Plugin.close`.
- ``close()`` can be called at any time, any number of times, opened or not.
- Importing the module that holds the class is cheap: heavy libraries (pybullet, rerun,
  scikit-learn estimators) are imported inside methods.
"""

from __future__ import annotations

import abc
import functools
import inspect
import typing
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any, ClassVar, Generic, Literal, TypeVar

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from sparsectl.types import (
    Event,
    FloatArray,
    ObjectEstimate,
    PoseSequence,
    RobotCommand,
    RobotState,
)

if typing.TYPE_CHECKING:
    from typing import Self

    from sparsectl.blueprint import View
    from sparsectl.recording import Recorder

__all__ = [
    "config_init",
    "PluginConfig",
    "Plugin",
    "Dataset",
    "Embedder",
    "InputDevice",
    "Robot",
    "GraspPlanner",
    "Perception",
    "Tick",
    "FAMILIES",
    "plugin_name",
]


class PluginConfig(BaseModel):
    """Base of every plugin's config: unknown keys are errors, every field has a description.

    Subclasses narrow ``type`` to ``Literal["their-name"]`` with that name as default.
    """

    model_config = ConfigDict(extra="forbid", validate_assignment=True, frozen=False)

    type: str = Field(description="Which plugin of the family to use (its registered name).")


ConfigT = TypeVar("ConfigT", bound=PluginConfig)


PluginT = TypeVar("PluginT", bound="Plugin[Any]")


def config_init(cls: type[PluginT]) -> type[PluginT]:
    """Class decorator: give ``cls`` an ``__init__`` whose keyword parameters are its Config
    fields, so that each parameter is written once (in the Config, with its description).

    For embedders, which follow scikit-learn's conventions (parameters are ``__init__``
    keywords, ``get_params``/``clone`` read its signature). The parameters keep the Config's
    defaults; ``__init__`` only stores them (scikit-learn's rule: validation happens through
    the Config, in ``from_config`` or ``fit``)::

        @config_init
        class MyEmbedder(Embedder):
            class Config(PluginConfig):
                type: Literal["mine"] = "mine"
                k: int = Field(8, ge=2, description="Neighbours.")
    """
    fields = {k: v for k, v in cls.Config.model_fields.items() if k != "type"}
    defaults = {name: info.get_default(call_default_factory=True) for name, info in fields.items()}
    params = [
        inspect.Parameter("self", inspect.Parameter.POSITIONAL_OR_KEYWORD),
        *(
            inspect.Parameter(name, inspect.Parameter.KEYWORD_ONLY, default=defaults[name])
            for name, info in fields.items()
        ),
    ]

    def __init__(self: Any, **kwargs: Any) -> None:
        unknown = set(kwargs) - set(defaults)
        if unknown:
            raise TypeError(
                f"{type(self).__name__}() got unexpected parameter(s) {sorted(unknown)}; "
                f"valid: {sorted(defaults)}"
            )
        for name, default in defaults.items():
            setattr(self, name, kwargs.get(name, default))

    __init__.__signature__ = inspect.Signature(params)  # type: ignore[attr-defined]
    __init__.__qualname__ = f"{cls.__qualname__}.__init__"
    lines = ["Parameters", "----------"]
    for name, info in fields.items():
        lines.append(f"{name} : default {defaults[name]!r}")
        lines.append(f"    {info.description}")
    __init__.__doc__ = "\n".join(lines)
    cls.__init__ = __init__  # type: ignore[method-assign,assignment]
    return cls


def plugin_name(cls: type) -> str:
    """The name a plugin class declares in ``Config.type: Literal[...]``.

    Raises TypeError, saying how to fix it, when the class does not declare exactly one name.
    """
    config = getattr(cls, "Config", None)
    if not (isinstance(config, type) and issubclass(config, PluginConfig)):
        raise TypeError(
            f"{cls.__module__}.{cls.__qualname__} has no nested `class Config(PluginConfig)`; "
            "add one with `type: Literal['your-name'] = 'your-name'`"
        )
    info = config.model_fields.get("type")
    annotation = info.annotation if info else None
    if typing.get_origin(annotation) is not Literal or len(typing.get_args(annotation)) != 1:
        raise TypeError(
            f"{cls.__module__}.{cls.__qualname__}.Config.type must be `Literal['your-name']` "
            f"with exactly one name, got {annotation!r}"
        )
    (name,) = typing.get_args(annotation)
    if info is None or info.default != name:
        raise TypeError(
            f"{cls.__module__}.{cls.__qualname__}.Config.type needs the default {name!r} "
            f"(write `type: Literal[{name!r}] = {name!r}`)"
        )
    return str(name)


def _close_once(fn: Callable[[Any], None]) -> Callable[[Any], None]:
    """Make a plugin's close() idempotent: each class's close body runs once per open()."""

    @functools.wraps(fn)
    def close(self: Any) -> None:
        done: set[int] = self.__dict__.setdefault("_sparsectl_closed", set())
        if id(fn) in done:
            return
        done.add(id(fn))
        fn(self)

    close.__sparsectl_close_once__ = True  # type: ignore[attr-defined]
    return close


class Plugin(Generic[ConfigT], metaclass=abc.ABCMeta):
    """Common behaviour of every plugin: config, context, resources, metrics.

    Parameters
    ----------
    config : the plugin's ``Config`` instance or a mapping validated into one (default: defaults).
    **context : what the pipeline hands down: ``rng`` (numpy Generator), ``recorder`` (a
        :class:`sparsectl.recording.Recorder` scoped to the plugin's entity path), ``run_dir``,
        and the other built plugins by slot name (``embedder``, ``robot``, ``perception``, ...).
    """

    group: ClassVar[str] = ""
    slot: ClassVar[str] = ""
    Config: ClassVar[type[PluginConfig]] = PluginConfig

    config: ConfigT

    def __init_subclass__(cls, **kwargs: Any) -> None:
        super().__init_subclass__(**kwargs)
        own_close = cls.__dict__.get("close")
        if own_close is not None and not getattr(own_close, "__sparsectl_close_once__", False):
            cls.close = _close_once(own_close)  # type: ignore[method-assign,assignment]

    def __init__(self, config: ConfigT | Mapping[str, Any] | None = None, **context: Any) -> None:
        if config is None:
            config = {}
        if isinstance(config, Mapping):
            config = typing.cast(
                ConfigT, self.Config.model_validate({"type": plugin_name(type(self)), **config})
            )
        elif not isinstance(config, self.Config):
            raise TypeError(
                f"{type(self).__name__} expects a {self.Config.__qualname__}, "
                f"got {type(config).__name__}"
            )
        self.config = config
        self._bind_context(context)

    def _bind_context(self, context: Mapping[str, Any]) -> None:
        # Private, so that scikit-learn-style embedders keep only their parameters as public
        # attributes; the properties below give defaults when nothing was bound.
        self._context = dict(context)

    @property
    def context(self) -> dict[str, Any]:
        """The context the plugin was built with (other plugins by slot, run_dir, ...)."""
        return typing.cast(dict[str, Any], self.__dict__.get("_context", {}))

    @property
    def rng(self) -> np.random.Generator:
        """The plugin's seeded random generator (from the run's seed; seed 0 when standalone)."""
        rng = self.context.get("rng") or self.__dict__.get("_default_rng")
        if rng is None:
            rng = self.__dict__["_default_rng"] = np.random.default_rng(0)
        return typing.cast(np.random.Generator, rng)

    @property
    def recorder(self) -> Recorder:
        """Where to log: a recorder scoped to the plugin's entity path (a no-op standalone)."""
        rec = self.context.get("recorder") or self.__dict__.get("_null_recorder")
        if rec is None:
            from sparsectl.recording import NullRecorder

            rec = self.__dict__["_null_recorder"] = NullRecorder()
        return typing.cast("Recorder", rec)

    @classmethod
    def name(cls) -> str:
        """The registered name (``Config.type``)."""
        return plugin_name(cls)

    @classmethod
    def from_config(cls, config: PluginConfig, **context: Any) -> Self:
        """Build an instance from a validated config (what :func:`sparsectl.build` calls)."""
        return cls(typing.cast(ConfigT, config), **context)

    def open(self) -> Self:
        """Acquire resources (files, sockets, windows, physics). Called once before the loop."""
        self.__dict__.pop("_sparsectl_closed", None)
        return self

    def close(self) -> None:
        """Release resources. Safe to call at any time and more than once."""

    def metrics(self) -> dict[str, Any]:
        """JSON-serialisable facts for the run's ``metrics.json`` (under the plugin's slot)."""
        return {}

    @classmethod
    def views(cls, config: Any) -> list[View]:
        """The views that show what this plugin records, for the run's layout (see
        :mod:`sparsectl.blueprint`); ``config`` is the plugin's validated Config. Paths are
        relative to the plugin's entity root. Views of one kind and name merge across plugins,
        views with nothing recorded are left out. Default (each family has its own): the
        plugin's scalars, one time-series view per recorded sub-tree."""
        from sparsectl.blueprint import series

        return [series(cls.slot or "plugin", "**", split=True)]

    def summary(self) -> str | None:
        """A short human-readable outcome (a table of task results), printed at the end of
        ``sparsectl run`` and stored in ``metrics.json`` under ``summary``; None for nothing."""
        return None

    def __enter__(self) -> Self:
        return self.open()

    def __exit__(self, *exc: object) -> None:
        self.close()

    def __repr__(self) -> str:
        return f"{type(self).__name__}({self.config!r})"


# --------------------------------------------------------------------------- families


class Dataset(Plugin[ConfigT]):
    """Yields hand-pose data: frames x features, timestamps, labels and a validity mask."""

    group = "sparsectl.datasets"
    slot = "dataset"

    @classmethod
    def views(cls, config: Any) -> list[View]:
        """Default: the data's summary text (3-D markers, when a dataset records them, are on
        its own timeline: the dataset contributes the view that shows them)."""
        from sparsectl.blueprint import document

        return [document("Dataset", "summary")]

    @abc.abstractmethod
    def load(self) -> PoseSequence:
        """Read or generate the data. Deterministic for the config and the context's rng."""
        raise NotImplementedError


class Embedder(Plugin[ConfigT]):
    """Learns a 2D control space from poses, with maps between the spaces.

    Embedders follow scikit-learn's estimator conventions: ``__init__`` takes the parameters as
    keyword arguments (the same names as the Config fields), ``fit`` returns self, fitted
    attributes end in ``_`` (``embedding_`` is N x 2). ``config`` is derived from the parameters,
    so ``get_params``/``set_params``/``sklearn.clone`` keep it consistent.
    """

    group = "sparsectl.embedders"
    slot = "embedder"

    @classmethod
    def from_config(cls, config: PluginConfig, **context: Any) -> Self:
        obj = cls(**config.model_dump(exclude={"type"}))
        obj._bind_context(context)
        return obj

    @property
    def config(self) -> ConfigT:  # type: ignore[override]
        return typing.cast(ConfigT, self.Config(type=self.name(), **self.get_params()))

    @classmethod
    def views(cls, config: Any) -> list[View]:
        """Default: the control space. How its points are drawn (small, constant on screen,
        no label per point: a label per point hides the path drawn over them) is in the data
        the embedder logs (``log_fitted``)."""
        from sparsectl.blueprint import control_space

        return [control_space("**")]

    @classmethod
    def _get_param_names(cls) -> list[str]:
        sig = inspect.signature(cls.__init__)
        return [
            p.name
            for p in sig.parameters.values()
            if p.name != "self" and p.kind not in (p.VAR_KEYWORD, p.VAR_POSITIONAL)
        ]

    def get_params(self, deep: bool = True) -> dict[str, Any]:
        """scikit-learn: the constructor parameters and their current values."""
        return {name: getattr(self, name) for name in self._get_param_names()}

    def set_params(self, **params: Any) -> Self:
        """scikit-learn: set constructor parameters (unknown names raise ValueError)."""
        valid = set(self._get_param_names())
        for key, value in params.items():
            if key not in valid:
                raise ValueError(f"invalid parameter {key!r} for {type(self).__name__}")
            setattr(self, key, value)
        return self

    def __sklearn_tags__(self) -> Any:
        from sklearn.utils import Tags, TargetTags, TransformerTags

        return Tags(
            estimator_type=None,
            target_tags=TargetTags(required=False),
            transformer_tags=TransformerTags(),
        )

    def __repr__(self) -> str:
        args = ", ".join(f"{k}={v!r}" for k, v in self.get_params().items())
        return f"{type(self).__name__}({args})"

    @abc.abstractmethod
    def fit(self, X: FloatArray, times: FloatArray | None = None, graph: Any = None) -> Self:
        """Learn the control space from poses X (N x D); ``graph`` is an optional precomputed
        neighbourhood graph (scipy sparse distance matrix) for graph-based embedders."""
        raise NotImplementedError

    @abc.abstractmethod
    def to_pose(self, z: FloatArray) -> FloatArray:
        """Control point(s) (2,) or (M, 2) -> pose(s) (D,) or (M, D)."""
        raise NotImplementedError

    @abc.abstractmethod
    def to_control(self, pose: FloatArray) -> FloatArray:
        """Pose(s) (D,) or (M, D) -> control point(s) (2,) or (M, 2)."""
        raise NotImplementedError

    def fit_draws_from_rng(self) -> bool:
        """Whether :meth:`fit` draws from the plugin's seeded ``rng`` with this config.

        Then the run's seed joins the fit's cache key (two seeds, two fits); otherwise the fit
        is a function of the data and config and one cached fit serves every seed. The
        pipeline checks the claim: a fit that moved the rng without declaring it is not
        cached. Default False.
        """
        return False

    def fit_sequence(self, data: PoseSequence) -> Self:
        """Fit on the valid frames of a dataset (what the pipeline calls)."""
        mask = np.asarray(data.mask, bool)
        return self.fit(data.poses[mask], times=data.times[mask])

    def log_fitted(self, data: PoseSequence) -> None:
        """Log the fitted control space to the recorder (``/embedding/...``). The pipeline calls
        it once, after fitting or after loading the fit from the cache. Default: the embedding
        as 2-D points; override to draw labels, trajectories, regions."""
        emb = getattr(self, "embedding_", None)
        if not self.recorder.enabled or emb is None:
            return
        import rerun as rr

        # small and unlabelled, in UI points (constant on screen): a label per point hides the
        # path drawn over them
        points = rr.Points2D(np.asarray(emb), radii=-2.0, show_labels=False)
        self.recorder.log("points", points, static=True)

    # ---- persistence: arrays of the fitted state in .npz, the rest as JSON metadata

    def _fitted_state(self) -> dict[str, Any]:
        """Fitted attributes to save. Default: every public attribute ending in ``_``."""
        return {k: v for k, v in vars(self).items() if k.endswith("_") and not k.startswith("_")}

    def _restore_state(self, state: Mapping[str, Any]) -> None:
        for key, value in state.items():
            setattr(self, key, value)

    def save(self, path: str) -> None:
        """Write the fitted model to ``path`` (.npz with a JSON metadata entry)."""
        import json

        from sparsectl import __version__

        arrays: dict[str, Any] = {}
        scalars: dict[str, Any] = {}
        for key, value in self._fitted_state().items():
            if isinstance(value, np.ndarray):
                arrays[key] = value
            elif isinstance(value, (bool, int, float, str, type(None), list, dict)):
                scalars[key] = value
            elif isinstance(value, np.generic):
                scalars[key] = value.item()
            else:
                raise TypeError(
                    f"{type(self).__name__}.{key} ({type(value).__name__}) cannot be saved; "
                    "override _fitted_state/_restore_state"
                )
        meta = {
            "format": "sparsectl-embedder/1",
            "sparsectl_version": __version__,
            "plugin": self.name(),
            "config": self.config.model_dump(mode="json"),
            "scalars": scalars,
        }
        with open(path, "wb") as fh:
            np.savez(fh, __meta__=np.array(json.dumps(meta)), **arrays)

    @classmethod
    def load(cls, path: str, **context: Any) -> Self:
        """Read a model written by :meth:`save`; refuses files of another plugin or format."""
        import json

        with np.load(path, allow_pickle=False) as npz:
            meta = json.loads(str(npz["__meta__"]))
            arrays = {k: npz[k] for k in npz.files if k != "__meta__"}
        if meta.get("format") != "sparsectl-embedder/1" or meta.get("plugin") != cls.name():
            raise ValueError(
                f"{path}: not a saved {cls.name()!r} embedder "
                f"(format {meta.get('format')!r}, plugin {meta.get('plugin')!r})"
            )
        obj = cls.from_config(cls.Config.model_validate(meta["config"]), **context)
        obj._restore_state({**meta["scalars"], **arrays})
        return obj


class InputDevice(Plugin[ConfigT]):
    """Produces typed input events each tick (cursor, hand frame, gesture, decision).

    ``produces`` lists the event types it can emit; the config validator checks it against the
    planner's ``consumes`` before anything starts.
    """

    group = "sparsectl.inputs"
    slot = "input"
    produces: ClassVar[tuple[type[Event], ...]] = ()

    @classmethod
    def views(cls, config: Any) -> list[View]:
        """Default: its 2-D points in the control space, its scalars by sub-tree."""
        from sparsectl.blueprint import control_space, series

        return [control_space("**"), series("input", "**", split=True)]

    @abc.abstractmethod
    def poll(self, t: float) -> Sequence[Event]:
        """Events that arrived up to simulated time t (may be empty). Never blocks for long."""
        raise NotImplementedError

    def feedback(self, tick: Tick) -> None:
        """What the person would see after a tick (state, planner status); default ignores it."""

    def done(self) -> bool:
        """True when the device has nothing more to say (a finished script); ends the run."""
        return False


class Robot(Plugin[ConfigT]):
    """A simulated robot in a scene: state, commands, kinematics, sensors, cameras."""

    group = "sparsectl.robots"
    slot = "robot"

    @property
    @abc.abstractmethod
    def joint_names(self) -> tuple[str, ...]:
        """Names of the actuated joints, in command order."""
        raise NotImplementedError

    @property
    @abc.abstractmethod
    def joint_limits(self) -> FloatArray:
        """(n, 2) lower and upper limits of the actuated joints (rad or m)."""
        raise NotImplementedError

    @classmethod
    def views(cls, config: Any) -> list[View]:
        """Default: the robot and the scene it works in (``/scene``) in the 3-D ``Scene``,
        framed on both; its scalars by sub-tree."""
        from sparsectl.blueprint import scene, series

        return [
            scene("**", "/scene/**", frame=("**", "/scene/**")),
            series("robot", "**", split=True),
        ]

    @property
    def postures(self) -> dict[str, dict[str, float]]:
        """Named postures a planner may command by name ({"power": {joint: target}, ...}, rad
        or m; joints a posture does not name keep their targets). Default: none."""
        return {}

    @abc.abstractmethod
    def reset(self, seed: int | None = None) -> None:
        """Put the robot and its scene in the initial state."""
        raise NotImplementedError

    @abc.abstractmethod
    def apply(self, command: RobotCommand) -> None:
        """Apply a planner's command (targets are clipped to the limits by the robot)."""
        raise NotImplementedError

    @abc.abstractmethod
    def step(self, dt: float) -> None:
        """Advance the simulation by dt seconds."""
        raise NotImplementedError

    @abc.abstractmethod
    def state(self) -> RobotState:
        """Joint positions, velocities and contacts now."""
        raise NotImplementedError


class Perception(Plugin[ConfigT]):
    """Turns camera data into object estimates (position, 6D pose)."""

    group = "sparsectl.perception"
    slot = "perception"
    rate_hz: ClassVar[float | None] = None  # None: every tick

    @classmethod
    def views(cls, config: Any) -> list[View]:
        """Default: its 3-D estimates in the ``Scene``, its scalars by sub-tree."""
        from sparsectl.blueprint import scene, series

        return [scene("**"), series("perception", "**", split=True)]

    @abc.abstractmethod
    def estimate(self, t: float) -> Sequence[ObjectEstimate]:
        """Estimates from the cameras of the robot/scene in the context."""
        raise NotImplementedError


@dataclass(slots=True)
class Tick:
    """What a planner sees each loop iteration."""

    index: int
    t: float
    dt: float
    events: Sequence[Event] = ()
    state: RobotState | None = None
    estimates: Sequence[ObjectEstimate] = ()
    info: dict[str, Any] = field(default_factory=dict)


class GraspPlanner(Plugin[ConfigT]):
    """The policy: turns input events + robot state + perception into robot commands.

    ``consumes``: event types it reads (an input must produce at least one of them).
    ``requires``: the other slots it needs in the config, and the capabilities its robot must
    have (names of :data:`sparsectl.capabilities.CAPABILITIES`: ``"kinematics"``,
    ``"contacts"``, ``"scene"``, ``"arm-and-hand"``); both are validated before anything starts.
    """

    group = "sparsectl.grasp"
    slot = "grasp"
    consumes: ClassVar[tuple[type[Event], ...]] = ()
    requires: ClassVar[tuple[str, ...]] = ()

    @classmethod
    def robot_capabilities(cls, config: Any) -> tuple[str, ...]:
        """The robot capabilities this planner needs with ``config`` (its validated Config).

        Default: the capability names in ``requires``. Override when a config field decides,
        e.g. a planner that can use a built-in model instead of the robot's kinematics.
        """
        from sparsectl.capabilities import CAPABILITIES

        return tuple(r for r in cls.requires if r in CAPABILITIES)

    @classmethod
    def views(cls, config: Any) -> list[View]:
        """Default: what it draws in 3-D in the ``Scene``, its scalars by sub-tree."""
        from sparsectl.blueprint import scene, series

        return [scene("**"), series("grasp", "**", split=True)]

    @abc.abstractmethod
    def step(self, tick: Tick) -> RobotCommand | None:
        """The command for this tick (None: keep the last one)."""
        raise NotImplementedError

    def done(self) -> bool:
        """True when the planner's task is over (the loop then ends early)."""
        return False


FAMILIES: dict[str, type[Plugin[Any]]] = {
    cls.slot: cls for cls in (Dataset, Embedder, InputDevice, Robot, GraspPlanner, Perception)
}
"""Slot name in a config -> family base class."""
