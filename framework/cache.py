"""The on-disk cache of fitted models, shared by every plugin that caches.

An entry is keyed on everything its model depends on: the data's content, the config, the
code that produced it and the numerical libraries that ran it. The code is fingerprinted from
source (:func:`code_fingerprint`): the module that defines the plugin and every ``sparsectl``
module it imports, transitively, including the imports inside functions and the compiled
extensions' binaries. So an edit of BP-Isomap's ``bp.py`` or a rebuilt ``_bp_kernel`` makes
the next run refit instead of reusing a model of the old code. (The alternative, a per-plugin
``cache_version`` that authors bump, fails silently the first time someone forgets.)

Layout: ``<root>/<kind>/<name>-<key><suffix>`` with a ``.json`` sidecar describing it (for
``sparsectl cache list``), written atomically; the root is ``$SPARSECTL_CACHE_DIR`` or
``$XDG_CACHE_HOME/sparsectl`` (``~/.cache/sparsectl``). A missing, torn, unreadable or
mismatching entry is refitted and overwritten, never trusted.
"""

from __future__ import annotations

import ast
import contextlib
import hashlib
import importlib.util
import json
import os
import time
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from pathlib import Path
from types import ModuleType
from typing import Any, Literal, TypeVar

__all__ = [
    "Cache",
    "CacheEntry",
    "CacheMiss",
    "cache_root",
    "clear",
    "code_fingerprint",
    "entries",
    "library_versions",
]

T = TypeVar("T")

FORMAT = 1
"""Layout version of the cache folder; part of every key."""

_LIBRARIES = ("numpy", "scipy", "scikit-learn")


def cache_root() -> Path:
    """``$SPARSECTL_CACHE_DIR``, else ``$XDG_CACHE_HOME/sparsectl``, else ``~/.cache/sparsectl``."""
    root = os.environ.get("SPARSECTL_CACHE_DIR") or os.path.join(
        os.environ.get("XDG_CACHE_HOME") or os.path.expanduser("~/.cache"), "sparsectl"
    )
    return Path(root)


# --------------------------------------------------------------------------- fingerprints

_file_hashes: dict[str, tuple[int, int, str]] = {}
_file_imports: dict[str, tuple[int, int, tuple[str, ...]]] = {}


def _stat_key(path: str) -> tuple[int, int]:
    st = os.stat(path)
    return st.st_mtime_ns, st.st_size


def _hash_file(path: str) -> str:
    key = _stat_key(path)
    hit = _file_hashes.get(path)
    if hit is not None and hit[:2] == key:
        return hit[2]
    digest = hashlib.sha256(Path(path).read_bytes()).hexdigest()
    _file_hashes[path] = (*key, digest)
    return digest


def _imports_of(
    path: str, module: str, is_package: bool, packages: frozenset[str]
) -> tuple[str, ...]:
    """Absolute names of the modules of ``packages`` (top-level names) that a source file
    imports, anywhere in it."""
    key = _stat_key(path)
    hit = _file_imports.get(path)
    if hit is None or hit[:2] != key:
        hit = (*key, _all_imports(path, module, is_package))
        _file_imports[path] = hit
    return tuple(n for n in hit[2] if n.partition(".")[0] in packages)


def _all_imports(path: str, module: str, is_package: bool) -> tuple[str, ...]:
    tree = ast.parse(Path(path).read_bytes(), filename=path)
    package = module if is_package else module.rpartition(".")[0]
    names: list[str] = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names += [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                parts = package.split(".")
                up = parts[: len(parts) - (node.level - 1)] if node.level > 1 else parts
                base = ".".join([*up, base] if base else up)
            names.append(base)
            names += [f"{base}.{a.name}" for a in node.names]  # `from pkg import module`
    return tuple(sorted(set(names)))


def _module_file(name: str) -> tuple[str, bool] | None:
    try:
        spec = importlib.util.find_spec(name)
    except (ImportError, ValueError):  # `from pkg import function`: not a module
        return None
    if spec is None or not spec.origin or spec.origin in ("built-in", "frozen"):
        return None
    return spec.origin, spec.submodule_search_locations is not None


def code_fingerprint(*roots: str | type | ModuleType) -> str:
    """SHA-256 of the code behind ``roots`` (module names, classes or modules).

    Covers each root's module and, transitively, every module of ``sparsectl`` or of a
    root's own top-level package that it imports, also inside functions (the plugins import
    heavy parts lazily); compiled extensions are hashed as their binaries. Other imports are
    libraries (see :func:`library_versions`).
    """
    todo: list[str] = []
    for root in roots:
        if isinstance(root, ModuleType):
            todo.append(root.__name__)
        elif isinstance(root, type):
            todo.append(root.__module__)
        else:
            todo.append(str(root))
    packages = frozenset({"sparsectl", *(n.partition(".")[0] for n in todo)})
    seen: set[str] = set()
    files: dict[str, str] = {}
    while todo:
        name = todo.pop()
        if name in seen:
            continue
        seen.add(name)
        found = _module_file(name)
        if found is None:
            continue
        path, is_package = found
        files[name] = _hash_file(path)
        if path.endswith(".py"):
            todo += [n for n in _imports_of(path, name, is_package, packages) if n not in seen]
    h = hashlib.sha256()
    for name in sorted(files):
        h.update(f"{name}={files[name]}\n".encode())
    return h.hexdigest()


def library_versions() -> dict[str, str]:
    """Versions of the numerical libraries a fit's numbers depend on."""
    from importlib.metadata import PackageNotFoundError, version

    out = {}
    for lib in _LIBRARIES:
        with contextlib.suppress(PackageNotFoundError):
            out[lib] = version(lib)
    return out


# --------------------------------------------------------------------------- entries


@dataclass(frozen=True)
class CacheMiss:
    """Why :meth:`Cache.load` gave no model: ``disabled``, ``missing``, or ``unreadable`` (an
    entry that is there but cannot be read: worth reporting)."""

    reason: Literal["disabled", "missing", "unreadable"]
    message: str

    def __str__(self) -> str:
        return self.message


@dataclass(frozen=True)
class CacheEntry:
    """One cached model: its file, sidecar facts and size."""

    kind: str
    path: Path
    size: int
    created: float
    meta: dict[str, Any]

    def as_json(self) -> dict[str, Any]:
        return {
            "kind": self.kind,
            "path": str(self.path),
            "size": self.size,
            "created": self.created,
            **self.meta,
        }


class Cache:
    """The entries of one kind of model (``embedders``, ``decoders``, ``gestures``, ...).

    Parameters
    ----------
    kind : a folder name under :func:`cache_root`.
    enabled : False makes every lookup a miss and every store a no-op (``--no-cache``).
    root : another cache root (tests).
    """

    def __init__(self, kind: str, *, enabled: bool = True, root: Path | None = None) -> None:
        if not kind or "/" in kind or kind.startswith("."):
            raise ValueError(f"cache kind must be a plain folder name, got {kind!r}")
        self.kind = kind
        self.enabled = enabled
        self.folder = (root or cache_root()) / kind

    @staticmethod
    def key(*, data: str, config: Any, code: str, **extra: Any) -> str:
        """The entry key: a hash of the data's content hash, the config (JSON), the code
        fingerprint, the library versions and any further inputs (seeds, ...)."""
        from sparsectl import __version__

        doc = {
            "format": FORMAT,
            "data": data,
            "config": config,
            "code": code,
            "sparsectl": __version__,
            "libraries": library_versions(),
            "extra": extra,
        }
        blob = json.dumps(doc, sort_keys=True, default=str).encode()
        return hashlib.sha256(blob).hexdigest()[:24]

    def path(self, name: str, key: str, suffix: str = ".npz") -> Path:
        """The file of entry ``key`` for a model called ``name``."""
        return self.folder / f"{name}-{key}{suffix}"

    def load(self, path: Path, reader: Callable[[Path], T]) -> tuple[T | None, CacheMiss | None]:
        """``(model, None)`` from an entry, or ``(None, miss)`` when there is none or it
        cannot be trusted (the caller refits and stores over it)."""
        if not self.enabled:
            return None, CacheMiss("disabled", "cache disabled")
        if not path.exists():
            return None, CacheMiss("missing", "not cached")
        try:
            return reader(path), None
        except Exception as exc:  # noqa: BLE001 - any unreadable entry is refitted, not fatal
            why = f"unreadable cache entry {path.name}: {type(exc).__name__}: {exc}"
            return None, CacheMiss("unreadable", why)

    def store(self, path: Path, writer: Callable[[Path], None], **meta: Any) -> str | None:
        """Write an entry atomically (a reader never sees half a file); returns an error
        text instead of raising (a read-only cache must not stop a run)."""
        if not self.enabled:
            return None
        tmp = path.with_name(f".{path.name}.tmp{os.getpid()}")
        try:
            path.parent.mkdir(parents=True, exist_ok=True)
            writer(tmp)
            os.replace(tmp, path)
            side = {"written": time.time(), **meta}
            side_tmp = tmp.with_suffix(".json")
            side_tmp.write_text(json.dumps(side, sort_keys=True, default=str), encoding="utf-8")
            os.replace(side_tmp, _sidecar(path))
        except Exception as exc:  # noqa: BLE001 - the model is in memory; report, go on
            for p in (tmp, tmp.with_suffix(".json")):
                with contextlib.suppress(OSError):
                    p.unlink()
            return f"{type(exc).__name__}: {exc}"
        return None


def _sidecar(path: Path) -> Path:
    return path.with_name(path.name + ".json")


def entries(root: Path | None = None, kind: str | None = None) -> list[CacheEntry]:
    """Every cached model (of one ``kind``), newest first."""
    base = root or cache_root()
    out = []
    folders: Iterable[Path] = [base / kind] if kind else sorted(base.glob("*"))
    for folder in folders:
        if not folder.is_dir():
            continue
        for p in folder.iterdir():
            if p.name.startswith(".") or p.name.endswith(".json") or not p.is_file():
                continue
            meta: dict[str, Any] = {}
            with contextlib.suppress(OSError, ValueError):
                meta = json.loads(_sidecar(p).read_text(encoding="utf-8"))
            st = p.stat()
            out.append(CacheEntry(folder.name, p, st.st_size, st.st_mtime, meta))
    return sorted(out, key=lambda e: e.created, reverse=True)


def clear(root: Path | None = None, kind: str | None = None) -> tuple[int, int]:
    """Delete the cached models (of one ``kind``); returns (files, bytes) removed."""
    n = size = 0
    for e in entries(root, kind):
        for p in (e.path, _sidecar(e.path)):
            with contextlib.suppress(OSError):
                size += p.stat().st_size
                p.unlink()
                n += p == e.path
    base = root or cache_root()
    for folder in [base / kind] if kind else list(base.glob("*")):
        # torn temporary files of interrupted writes go too
        for p in folder.glob(".*.tmp*") if folder.is_dir() else []:
            with contextlib.suppress(OSError):
                p.unlink()
    return n, size
