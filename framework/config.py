"""Experiment configs: YAML -> pydantic, with errors that name the file, line and field.

A config is one YAML file::

    name: quickstart
    seed: 0
    loop: {rate_hz: 60, duration_s: 20, realtime: false}
    dataset: {type: synthetic-hand, preset: rss2007}
    embedder: {type: bp-isomap, n_neighbors: 8}
    input: {type: simulated-user}
    robot: {type: dlr-hit-hand}
    grasp: {type: subspace}
    record: {rrd: true, spawn: false}

Each plugin slot's ``type`` selects a plugin from the registry, whose ``Config`` validates the
rest of the section, so third-party plugins validate exactly like built-ins. ``extends:`` names
one or more base files (relative to this one) that are deep-merged underneath; when a slot's
``type`` differs from the base's, the slot is replaced instead of merged (the base's keys belong
to another plugin). Command-line overrides (``--set embedder.n_neighbors=12``) are applied last.
"""

from __future__ import annotations

import copy
import difflib
import typing
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Annotated, Any, TypeVar, Union

import yaml
from pydantic import BaseModel, ConfigDict, Field, SerializeAsAny, ValidationError

from sparsectl.plugin import FAMILIES, GraspPlanner, InputDevice, PluginConfig
from sparsectl.registry import GROUPS, Registry
from sparsectl.registry import registry as default_registry

SLOTS: tuple[str, ...] = tuple(FAMILIES)
"""Plugin slots of a run config, in build order."""

M = TypeVar("M", bound=BaseModel)
Location = tuple[str, int]  # (file, 1-based line; 0 when unknown)
CLI = "<command line>"


@dataclass(frozen=True)
class Problem:
    """One thing wrong with a config."""

    file: str
    line: int
    path: str
    message: str

    def __str__(self) -> str:
        where = f"{self.file}:{self.line}" if self.line else self.file
        return f"{where} {self.path}: {self.message}" if self.path else f"{where} {self.message}"


class ConfigError(ValueError):
    """A config that cannot be used; ``str()`` is one line per problem, by file and line (the
    command line's ``--set`` problems after the file's)."""

    def __init__(self, problems: Sequence[Problem]) -> None:
        self.problems = sorted(
            problems, key=lambda p: (p.file.startswith("--set"), p.file, p.line or 1 << 30)
        )
        super().__init__("\n".join(str(p) for p in self.problems))


# --------------------------------------------------------------------------- the models


class LoopConfig(BaseModel):
    """How the control loop runs."""

    model_config = ConfigDict(extra="forbid")
    rate_hz: float = Field(60.0, gt=0, le=100_000, description="Loop rate in simulated Hz.")
    duration_s: float = Field(10.0, gt=0, description="Simulated duration of the run, seconds.")
    realtime: bool = Field(
        False, description="Pace the loop to the wall clock (for people); false runs flat out."
    )


class RecordConfig(BaseModel):
    """What the run records."""

    model_config = ConfigDict(extra="forbid")
    rrd: bool = Field(True, description="Write recording.rrd in the run folder.")
    spawn: bool = Field(
        False, description="Open a live Rerun viewer when one can run (never in headless runs)."
    )


class RunConfig(BaseModel):
    """A whole experiment: the loop, the recording, and one plugin config per slot."""

    model_config = ConfigDict(extra="forbid")
    name: str = Field("run", description="Experiment name (the run folder's parent).")
    seed: int = Field(0, ge=0, description="Seed of every random generator in the run.")
    base_dir: str | None = Field(
        None,
        description="Folder that relative file paths in plugin sections are resolved against; "
        "relative to this file's folder (default: the directory sparsectl runs in; the run "
        "folder's config.yaml records it as an absolute path).",
    )
    loop: LoopConfig = Field(default_factory=LoopConfig, description="Control loop settings.")
    record: RecordConfig = Field(default_factory=RecordConfig, description="Recording settings.")
    dataset: SerializeAsAny[PluginConfig] | None = Field(None, description="Hand-pose data.")
    embedder: SerializeAsAny[PluginConfig] | None = Field(None, description="Control subspace.")
    input: SerializeAsAny[PluginConfig] | None = Field(None, description="Input device.")
    robot: SerializeAsAny[PluginConfig] | None = Field(None, description="Simulated robot.")
    grasp: SerializeAsAny[PluginConfig] | None = Field(None, description="Grasp planner.")
    perception: SerializeAsAny[PluginConfig] | None = Field(None, description="Perception.")

    def slots(self) -> dict[str, PluginConfig]:
        """The plugin sections that are present, in build order."""
        return {s: c for s in SLOTS if (c := getattr(self, s)) is not None}

    def to_yaml(self) -> str:
        """The resolved config as YAML (what the run folder stores)."""
        return yaml.safe_dump(self.model_dump(mode="json"), sort_keys=False)


# --------------------------------------------------------------------------- YAML with lines


@dataclass
class _Doc:
    data: dict[str, Any]
    where: dict[tuple[str, ...], Location] = field(default_factory=dict)
    overrides: dict[tuple[str, ...], str] = field(default_factory=dict)
    """Dotted path -> the ``--set`` text that set it."""
    before_overrides: dict[str, Any] | None = None
    """The data as the files had it (a deep copy taken before the first ``--set``)."""


def _read_yaml(path: Path, shown: str) -> _Doc:
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise ConfigError([Problem(shown, 0, "", "file not found")]) from None
    except (OSError, UnicodeDecodeError) as exc:
        raise ConfigError([Problem(shown, 0, "", f"cannot read: {exc}")]) from None
    loader = yaml.SafeLoader(text)
    try:
        node = loader.get_single_node()
        data = loader.construct_document(node) if node is not None else {}
    except yaml.MarkedYAMLError as exc:
        mark = exc.problem_mark or exc.context_mark
        line = mark.line + 1 if mark else 0
        what = " ".join(str(x) for x in (exc.context, exc.problem) if x)
        raise ConfigError([Problem(shown, line, "", f"YAML syntax error: {what}")]) from None
    except yaml.YAMLError as exc:
        raise ConfigError([Problem(shown, 0, "", f"YAML error: {exc}")]) from None
    finally:
        loader.dispose()
    if data is None:
        data = {}
    if not isinstance(data, dict):
        raise ConfigError(
            [Problem(shown, 1, "", f"a config must be a mapping, got {type(data).__name__}")]
        )
    doc = _Doc(data)
    problems: list[Problem] = []
    _walk(node, (), shown, doc.where, problems)
    if problems:
        raise ConfigError(problems)
    return doc


def _walk(
    node: Any,
    path: tuple[str, ...],
    shown: str,
    where: dict[tuple[str, ...], Location],
    problems: list[Problem],
) -> None:
    if isinstance(node, yaml.MappingNode):
        seen: set[str] = set()
        for key_node, value_node in node.value:
            key = str(key_node.value)
            sub = (*path, key)
            line = key_node.start_mark.line + 1
            if key in seen:
                problems.append(Problem(shown, line, ".".join(sub), "duplicate key"))
            seen.add(key)
            where[sub] = (shown, line)
            _walk(value_node, sub, shown, where, problems)
    elif isinstance(node, yaml.SequenceNode):
        for i, item in enumerate(node.value):
            sub = (*path, str(i))
            where[sub] = (shown, item.start_mark.line + 1)
            _walk(item, sub, shown, where, problems)


def _merge(base: _Doc, over: _Doc) -> _Doc:
    """Deep-merge ``over`` onto ``base``; a slot whose plugin type changes is replaced."""

    def merge(a: Any, b: Any, path: tuple[str, ...]) -> Any:
        if not (isinstance(a, dict) and isinstance(b, dict)):
            return b
        if len(path) == 1 and path[0] in SLOTS and "type" in b and b.get("type") != a.get("type"):
            for key in [k for k in where if k[: len(path)] == path]:
                del where[key]
            return b
        out = dict(a)
        for key, value in b.items():
            out[key] = merge(a.get(key), value, (*path, str(key))) if key in a else value
        return out

    where = dict(base.where)
    data = merge(base.data, over.data, ())
    where.update(over.where)
    return _Doc(data, where)


def _display(path: Path) -> str:
    try:
        return str(path.resolve().relative_to(Path.cwd().resolve()))
    except ValueError:
        return str(path)


def _resolve_extends(path: Path, stack: tuple[Path, ...] = ()) -> _Doc:
    path = path.resolve()
    shown = _display(path)
    doc = _read_yaml(path, shown)
    ext = doc.data.pop("extends", None)
    if ext is None:
        return doc
    line = doc.where.get(("extends",), (shown, 0))[1]
    bases = [ext] if isinstance(ext, str) else ext
    if not (isinstance(bases, list) and all(isinstance(b, str) for b in bases)):
        raise ConfigError(
            [Problem(shown, line, "extends", "must be a file name or a list of them")]
        )
    merged = _Doc({})
    for base in bases:
        base_path = (path.parent / base).resolve()
        if base_path == path or base_path in stack:
            chain = " -> ".join(_display(p) for p in (*stack, path, base_path))
            raise ConfigError([Problem(shown, line, "extends", f"extends cycle: {chain}")])
        if not base_path.is_file():
            raise ConfigError(
                [Problem(shown, line, "extends", f"base config {base!r} not found ({base_path})")]
            )
        merged = _merge(merged, _resolve_extends(base_path, (*stack, path)))
    return _merge(merged, doc)


def parse_override(text: str) -> tuple[tuple[str, ...], Any]:
    """``'embedder.n_neighbors=12'`` -> (('embedder', 'n_neighbors'), 12); values are YAML."""
    key, sep, raw = text.partition("=")
    path = tuple(p for p in key.strip().split("."))
    if not sep or not all(path):
        raise ConfigError([Problem(CLI, 0, "--set", f"{text!r} is not KEY.PATH=VALUE")])
    try:
        value = yaml.safe_load(raw) if raw.strip() else ""
    except yaml.YAMLError:
        value = raw
    return path, value


def _apply_overrides(doc: _Doc, overrides: Iterable[str]) -> None:
    overrides = list(overrides)
    if overrides and doc.before_overrides is None:
        doc.before_overrides = copy.deepcopy(doc.data)
    for text in overrides:
        path, value = parse_override(text)
        node: Any = doc.data
        for i, part in enumerate(path[:-1]):
            nxt = node.get(part)
            if not isinstance(nxt, dict):
                if nxt is not None:
                    msg = f"cannot set {'.'.join(path)}: {'.'.join(path[: i + 1])} is not a mapping"
                    raise ConfigError([Problem(CLI, 0, "--set", msg)])
                nxt = node[part] = {}
            node = nxt
        if len(path) == 2 and path[0] in SLOTS and path[1] == "type" and node.get("type") != value:
            node.clear()  # a different plugin: the old plugin's keys do not apply
        node[path[-1]] = value
        doc.where[path] = (f"--set {text}", 0)
        doc.overrides[path] = text


# --------------------------------------------------------------------------- validation


def _describe_error(err: Mapping[str, Any], model: type[BaseModel] | None) -> str:
    kind = err.get("type", "")
    if kind == "extra_forbidden" and model is not None:
        key = str(err["loc"][-1])
        allowed = _fields_at(model, err["loc"][:-1])
        hint = closest(key, allowed)
        did = f"; did you mean {hint!r}?" if hint else ""
        return f"unknown key {key!r}{did} (allowed: {', '.join(allowed) or 'none'})"
    if kind == "missing":
        return "required field is missing"
    value = err.get("input")
    got = "" if isinstance(value, (dict, list)) else f" (got {value!r})"
    return f"{err.get('msg', 'invalid')}{got}"


def _edit_distance(a: str, b: str) -> int:
    """Optimal string alignment distance: insertions, deletions, substitutions and swaps of two
    neighbouring letters each cost 1 (a swapped pair, the commonest typo, is one edit)."""
    d = [[i + j if i * j == 0 else 0 for j in range(len(b) + 1)] for i in range(len(a) + 1)]
    for i in range(1, len(a) + 1):
        for j in range(1, len(b) + 1):
            d[i][j] = min(
                d[i - 1][j] + 1, d[i][j - 1] + 1, d[i - 1][j - 1] + (a[i - 1] != b[j - 1])
            )
            if i > 1 and j > 1 and a[i - 1] == b[j - 2] and a[i - 2] == b[j - 1]:
                d[i][j] = min(d[i][j], d[i - 2][j - 2] + 1)
    return d[len(a)][len(b)]


def closest(word: str, candidates: Iterable[str]) -> str | None:
    """The candidate nearest ``word`` by edit distance (ties: the most similar by difflib),
    if it is near enough to be what was meant (at most a third of the word's letters off)."""
    scored = [
        (
            _edit_distance(word.lower(), c.lower()),
            -difflib.SequenceMatcher(None, word, c).ratio(),
            c,
        )
        for c in candidates
    ]
    if not scored:
        return None
    dist, _, best = min(scored)
    return best if dist <= max(1, len(word) // 3) else None


def _model_in(annotation: Any) -> type[BaseModel] | None:
    """The pydantic model an annotation holds (``M``, ``M | None``, ``list[M]``, ``dict[str,
    M]``...), if any."""
    if isinstance(annotation, type) and issubclass(annotation, BaseModel):
        return annotation
    for arg in typing.get_args(annotation):
        found = _model_in(arg)
        if found is not None:
            return found
    return None


def _fields_at(model: type[BaseModel], loc: Sequence[Any]) -> list[str]:
    current: type[BaseModel] = model
    for part in loc:
        fld = current.model_fields.get(str(part))
        if fld is None:
            if isinstance(part, int) or str(part).isdigit() or str(part) in ("", "*"):
                continue  # a list index or a dict key: the item's model is already current
            return []
        found = _model_in(fld.annotation)
        if found is None:
            return []
        current = found
    return sorted(current.model_fields)


def _locate(doc: _Doc, path: tuple[str, ...], default_file: str) -> Location:
    for n in range(len(path), 0, -1):
        if path[:n] in doc.where:
            return doc.where[path[:n]]
    return (default_file, 0)


def _problems_from(
    exc: ValidationError,
    prefix: tuple[str, ...],
    doc: _Doc,
    shown: str,
    model: type[BaseModel],
) -> list[Problem]:
    out = []
    for err in exc.errors():
        loc = tuple(str(x) for x in err["loc"])
        file, line = _locate(doc, (*prefix, *loc), shown)
        out.append(Problem(file, line, ".".join((*prefix, *loc)), _describe_error(err, model)))
    return out


def _blame_overrides(
    problems: list[Problem], slot: str, model: type[BaseModel], doc: _Doc
) -> list[Problem]:
    """A section-wide check (a plugin's own model validator) that fails only because of a
    ``--set`` is that ``--set``'s problem, not the YAML line of the section: the section as the
    files have it is validated again to tell."""
    texts = [t for path, t in doc.overrides.items() if path[0] == slot]
    if not texts or doc.before_overrides is None:
        return problems
    whole = [p for p in problems if p.path == slot]
    if not whole:
        return problems
    original = doc.before_overrides.get(slot)
    if isinstance(original, dict) and original.get("type") == doc.data[slot].get("type"):
        try:
            model.model_validate(original)
        except ValidationError:
            return problems  # the files' section is wrong by itself
    where = " ".join(f"--set {t}" for t in texts)
    return [Problem(where, 0, p.path, p.message) if p in whole else p for p in problems]


def load_settings(path: str | Path, model: type[M]) -> M:
    """A YAML file of settings validated as ``model`` (a command's own config, not a run's);
    :class:`ConfigError` names the file, line and field of each problem."""
    path = Path(path)
    shown = _display(path)
    doc = _read_yaml(path, shown)
    try:
        return model.model_validate(doc.data)
    except ValidationError as exc:
        raise ConfigError(_problems_from(exc, (), doc, shown, model)) from None


def _names(events: Iterable[type]) -> str:
    return ", ".join(e.__name__ for e in events) or "nothing"


def validate(
    data: Mapping[str, Any],
    *,
    source: str = "<config>",
    registry: Registry | None = None,
    _doc: _Doc | None = None,
) -> RunConfig:
    """Validate a config mapping into a :class:`RunConfig` (plugin sections typed by plugin)."""
    reg = registry or default_registry
    doc = _doc or _Doc(dict(data))
    data = dict(doc.data)
    problems: list[Problem] = []
    sections: dict[str, PluginConfig] = {}
    classes: dict[str, type] = {}
    for slot in SLOTS:
        raw = data.pop(slot, None)
        if raw is None:
            continue
        file, line = _locate(doc, (slot,), source)
        if not isinstance(raw, dict):
            problems.append(
                Problem(file, line, slot, f"must be a mapping with a `type`, got {raw!r}")
            )
            continue
        known = reg.names(GROUPS[slot])
        name = raw.get("type")
        if name is None:
            problems.append(
                Problem(file, line, f"{slot}.type", f"missing (known: {', '.join(known)})")
            )
            continue
        file, line = _locate(doc, (slot, "type"), source)
        infos = reg.named(GROUPS[slot], str(name))
        if not any(i.ok for i in infos):
            if infos:
                i = infos[0]
                msg = f"{name!r} ({i.distribution} {i.version}) failed to load: {i.error}"
            else:
                msg = f"{name!r} is not a known {slot} (known: {', '.join(known) or 'none'})"
            problems.append(Problem(file, line, f"{slot}.type", msg))
            continue
        cls = reg.get(GROUPS[slot], str(name))
        try:
            sections[slot] = cls.Config.model_validate(raw)
            classes[slot] = cls
        except ValidationError as exc:
            found = _problems_from(exc, (slot,), doc, source, cls.Config)
            problems += _blame_overrides(found, slot, cls.Config, doc)
    try:
        run = RunConfig.model_validate(data)
    except ValidationError as exc:
        problems += _problems_from(exc, (), doc, source, RunConfig)
        run = None
    problems += _check_wiring(classes, doc, source, sections)
    if problems or run is None:
        raise ConfigError(problems)
    for slot, section in sections.items():
        setattr(run, slot, section)
    return run


def _check_wiring(
    classes: Mapping[str, Any],
    doc: _Doc,
    source: str,
    sections: Mapping[str, PluginConfig] | None = None,
) -> list[Problem]:
    """Cross-slot rules: a planner's required slots exist, its robot has the capabilities it
    needs, and its input speaks its language."""
    from sparsectl.capabilities import CAPABILITIES, capability_members, missing_members

    problems = []
    planner = classes.get("grasp")
    if planner is not None and issubclass(planner, GraspPlanner):
        file, line = _locate(doc, ("grasp", "type"), source)
        for need in planner.requires:
            if need in CAPABILITIES:
                continue
            if need not in classes and need not in doc.data:
                problems.append(
                    Problem(
                        file, line, "grasp.type", f"{planner.name()!r} needs a `{need}` section"
                    )
                )
        robot = classes.get("robot")
        section = (sections or {}).get("grasp")
        if robot is not None and section is not None:
            for need in planner.robot_capabilities(section):
                lacks = missing_members(robot, need)
                if lacks:
                    members = ", ".join(capability_members(CAPABILITIES[need]))
                    rfile, rline = _locate(doc, ("robot", "type"), source)
                    problems.append(
                        Problem(
                            rfile,
                            rline,
                            "robot.type",
                            f"grasp {planner.name()!r} needs a robot with {need} ({members}); "
                            f"robot {robot.name()!r} lacks {', '.join(lacks)}",
                        )
                    )
        device = classes.get("input")
        if device is not None and issubclass(device, InputDevice) and planner.consumes:
            if not any(issubclass(p, c) for p in device.produces for c in planner.consumes):
                file, line = _locate(doc, ("input", "type"), source)
                problems.append(
                    Problem(
                        file,
                        line,
                        "input.type",
                        f"input {device.name()!r} produces {_names(device.produces)} but grasp "
                        f"{planner.name()!r} consumes {_names(planner.consumes)}",
                    )
                )
    if "embedder" in classes and "dataset" not in classes and "dataset" not in doc.data:
        file, line = _locate(doc, ("embedder", "type"), source)
        problems.append(Problem(file, line, "embedder", "needs a `dataset` section to fit from"))
    return problems


def load(
    path: str | Path,
    overrides: Iterable[str] = (),
    *,
    registry: Registry | None = None,
) -> RunConfig:
    """Read, extend, override and validate a config file. Raises :class:`ConfigError`."""
    path = Path(path)
    doc = _resolve_extends(path)
    _apply_overrides(doc, overrides)
    doc.data.setdefault("name", path.stem)
    run = validate(doc.data, source=_display(path.resolve()), registry=registry, _doc=doc)
    # Plugin paths stay relative to where sparsectl runs unless the config says otherwise; the
    # absolute folder is recorded so that the run folder's config.yaml re-runs from anywhere.
    folder = path.resolve().parent
    run.base_dir = str(folder / run.base_dir) if run.base_dir else str(Path.cwd().resolve())
    return run


# --------------------------------------------------------------------------- JSON schema


def json_schema(registry: Registry | None = None) -> dict[str, Any]:
    """JSON Schema of run configs with every installed plugin's config (for editors)."""
    from pydantic import create_model

    reg = registry or default_registry
    fields: dict[str, Any] = {}
    for slot in SLOTS:
        configs = [i.cls.Config for i in reg.discover(GROUPS[slot]) if i.ok and i.cls]
        if not configs:
            fields[slot] = (None, Field(None, description=f"No {slot} plugin is installed."))
            continue
        union: Any = (
            configs[0]
            if len(configs) == 1
            else Annotated[
                Union[tuple(configs)], Field(discriminator="type")  # noqa: UP007
            ]
        )
        fields[slot] = (
            union | None,
            Field(None, description=RunConfig.model_fields[slot].description),
        )
    model = create_model("SparsectlRunConfig", __base__=RunConfig, **fields)
    schema = model.model_json_schema()
    schema["properties"]["extends"] = {
        "description": "Base config file(s), relative to this one, deep-merged underneath.",
        "anyOf": [{"type": "string"}, {"type": "array", "items": {"type": "string"}}],
    }
    schema["$schema"] = "https://json-schema.org/draft/2020-12/schema"
    schema["title"] = "sparsectl run config"
    return schema


def with_gui(run: RunConfig) -> RunConfig:
    """Switch on the ``gui`` field of every plugin config that has one (``run --gui``)."""
    for section in run.slots().values():
        if "gui" in type(section).model_fields:
            setattr(section, "gui", True)  # noqa: B010 - a field only some configs have
    return run
