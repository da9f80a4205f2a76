"""Entry-point plugin registry for costs, samplers and optimizers.

Built-ins and third-party plugins take the same path: both are entry points declared in a
distribution's metadata (``setup.cfg`` ``[options.entry_points]``). A third-party cost is a
pip package with one line::

    [options.entry_points]
    vf_lightning.costs =
        my_cost = my_package.costs:MyCost

Behaviour (after pytest/pluggy, xarray backends, gymnasium and timm registries):

* listing reads metadata only and never imports a plugin, so one broken plugin cannot break
  ``python -m vf_lightning plugins``;
* a plugin is imported when it is used; an import failure raises :class:`PluginLoadError`
  naming the plugin, its entry point and distribution, with the original exception chained;
* an unknown name raises :class:`UnknownPluginError` listing the installed names and a
  "did you mean";
* a third-party plugin whose name collides with a built-in is refused (the built-in is used,
  a warning names the refused distribution);
* two third-party distributions offering one name: the first by distribution name is used and
  a warning names both;
* the loaded object must subclass the group's base class, else ``TypeError``.
"""

from __future__ import annotations

import difflib
import importlib.metadata as metadata
import inspect
import warnings
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from vf_lightning.base import Cost, Optimizer, Sampler

__all__ = [
    "BUILTIN_DISTRIBUTION",
    "GROUPS",
    "PluginInfo",
    "PluginLoadError",
    "UnknownPluginError",
    "build",
    "list_plugins",
    "load",
    "resolved_spec",
]

#: The distribution whose entry points count as built-ins.
BUILTIN_DISTRIBUTION = "vf-lightning"

#: Short group name -> (entry-point group, required base class).
GROUPS: dict[str, tuple[str, type]] = {
    "costs": ("vf_lightning.costs", Cost),
    "samplers": ("vf_lightning.samplers", Sampler),
    "optimizers": ("vf_lightning.optimizers", Optimizer),
}


class PluginLoadError(ImportError):
    """A registered plugin could not be imported."""


class UnknownPluginError(KeyError):
    """No plugin of that name is installed in the group."""

    def __str__(self) -> str:  # KeyError quotes its message; keep it readable
        return str(self.args[0])


@dataclass(frozen=True)
class PluginInfo:
    """One registered plugin, read from metadata without importing it."""

    group: str
    name: str
    target: str
    distribution: str
    version: str
    status: str = "ok"

    @property
    def builtin(self) -> bool:
        return _normalise(self.distribution) == _normalise(BUILTIN_DISTRIBUTION)


def _normalise(dist_name: str) -> str:
    return dist_name.lower().replace("_", "-").replace(".", "-")


def _group(group: str) -> tuple[str, str, type]:
    """Accept a short name ('costs') or a full one ('vf_lightning.costs')."""
    for short, (full, base) in GROUPS.items():
        if group in (short, full):
            return short, full, base
    raise ValueError(
        f"unknown plugin group {group!r}; expected one of {sorted(GROUPS)} "
        f"(or {sorted(full for full, _ in GROUPS.values())})"
    )


def _entry_points(full_group: str) -> list[tuple[metadata.EntryPoint, str, str]]:
    """(entry point, distribution name, version) for a group, de-duplicated.

    The same distribution can be visible twice on ``sys.path`` (e.g. an editable install
    plus a build directory); keep its first occurrence only.
    """
    seen: set[tuple[str, str]] = set()
    found = []
    for ep in metadata.entry_points(group=full_group):
        dist = getattr(ep, "dist", None)
        dist_name = dist.metadata["Name"] if dist is not None else "<unknown>"
        version = dist.version if dist is not None else "?"
        key = (_normalise(dist_name), ep.name)
        if key in seen:
            continue
        seen.add(key)
        found.append((ep, dist_name, version))
    return found


def _resolve(full_group: str) -> tuple[dict[str, tuple[metadata.EntryPoint, str, str]], list[PluginInfo]]:
    """Decide which entry point serves each name; report every entry point with its status."""
    by_name: dict[str, list[tuple[metadata.EntryPoint, str, str]]] = {}
    for item in _entry_points(full_group):
        by_name.setdefault(item[0].name, []).append(item)
    chosen: dict[str, tuple[metadata.EntryPoint, str, str]] = {}
    infos: list[PluginInfo] = []
    for name in sorted(by_name):
        items = sorted(by_name[name], key=lambda it: (_normalise(it[1]) != _normalise(BUILTIN_DISTRIBUTION), _normalise(it[1])))
        builtin = [it for it in items if _normalise(it[1]) == _normalise(BUILTIN_DISTRIBUTION)]
        winner = items[0]
        chosen[name] = winner
        for it in items:
            if it is winner:
                status = "ok"
            elif builtin:
                status = f"refused: name collides with the built-in {name!r}"
            else:
                status = f"shadowed by {winner[1]} (duplicate name)"
            infos.append(PluginInfo(full_group.rsplit(".", 1)[-1], name, it[0].value, it[1], it[2], status))
    return chosen, infos


def list_plugins(group: str | None = None) -> list[PluginInfo]:
    """Every registered plugin (of one group, or all), from metadata only; imports nothing."""
    groups = [_group(group)[1]] if group else [full for full, _ in GROUPS.values()]
    infos: list[PluginInfo] = []
    for full in groups:
        infos.extend(_resolve(full)[1])
    return infos


def names(group: str) -> list[str]:
    """The usable plugin names of a group."""
    return sorted(_resolve(_group(group)[1])[0])


def load(group: str, name: str) -> type:
    """Import and return the plugin class registered as ``name`` in ``group``.

    Raises:
        UnknownPluginError: no such name; the message lists installed names.
        PluginLoadError: the plugin's module failed to import (cause chained).
        TypeError: the loaded object is not a subclass of the group's base class.
    """
    short, full, base = _group(group)
    chosen, infos = _resolve(full)
    if name not in chosen:
        installed = sorted(chosen)
        close = difflib.get_close_matches(name, installed, n=1)
        hint = f" Did you mean {close[0]!r}?" if close else ""
        raise UnknownPluginError(
            f"no {short[:-1]} plugin named {name!r} in group {full!r}; installed: "
            f"{', '.join(installed) or '(none)'}.{hint}"
        )
    for info in infos:
        if info.name == name and info.status != "ok":
            warnings.warn(
                f"plugin {name!r} from distribution {info.distribution!r} ({info.target}) is "
                f"{info.status}; using {chosen[name][1]!r} ({chosen[name][0].value})",
                stacklevel=2,
            )
    ep, dist_name, version = chosen[name]
    try:
        obj = ep.load()
    except Exception as exc:
        raise PluginLoadError(
            f"could not load {short[:-1]} plugin {name!r} (entry point {ep.name} = {ep.value} "
            f"in group {full!r}, distribution {dist_name} {version}): "
            f"{type(exc).__name__}: {exc}"
        ) from exc
    if not (isinstance(obj, type) and issubclass(obj, base)):
        raise TypeError(
            f"{short[:-1]} plugin {name!r} ({ep.value}, distribution {dist_name}) is "
            f"{obj!r}, which is not a subclass of {base.__module__}.{base.__qualname__}"
        )
    return obj


def _init_parameters(cls: type) -> set[str] | None:
    """Keyword arguments ``cls(...)`` takes: its ``__init__``'s, and its bases' while each
    ``__init__`` passes ``**kwargs`` on; ``None`` when the chain stays open (``**kwargs`` that
    no base in the project's hierarchy closes, e.g. a plugin forwarding them elsewhere)."""
    names: set[str] = set()
    for klass in cls.__mro__[:-1]:  # not object
        init = vars(klass).get("__init__")
        if init is None:
            continue
        params = list(inspect.signature(init).parameters.values())[1:]
        names.update(p.name for p in params if p.kind not in (p.VAR_POSITIONAL, p.VAR_KEYWORD))
        if not any(p.kind is p.VAR_KEYWORD for p in params):
            return names
    return None


def _construct(cls: type, init_args: dict[str, Any], what: str) -> Any:
    """``cls(**init_args)``; an argument the plugin does not take is named with the ones it does."""
    accepted = _init_parameters(cls)
    unknown = sorted(set(init_args) - accepted) if accepted is not None else []
    if unknown:
        raise ValueError(f"{what} does not take {unknown}; its arguments are {sorted(accepted)}")
    return cls(**init_args)


def _class_and_args(group: str, spec: Mapping[str, Any]) -> tuple[type, dict[str, Any], str] | None:
    """``(class, init_args, what)`` of a mapping spec (``{"name": ..., **init_args}``, with or
    without an ``init_args`` mapping, or ``{"class_path": ..., "init_args": ...}``); ``None``
    for a mapping with neither key. ``what`` names the plugin in error messages."""
    short, _full, base = _group(group)
    spec = dict(spec)
    if "class_path" in spec:
        cls = import_class_path(spec["class_path"])
        if not (isinstance(cls, type) and issubclass(cls, base)):
            raise TypeError(
                f"class_path {spec['class_path']!r} is not a subclass of {base.__qualname__}"
            )
        extra = set(spec) - {"class_path", "init_args"}
        if extra:
            raise ValueError(f"unexpected keys {sorted(extra)} next to class_path; put them in init_args")
        return cls, dict(spec.get("init_args") or {}), f"{short[:-1]} {spec['class_path']!r}"
    if "name" in spec:
        name = spec.pop("name")
        init_args = dict(spec.pop("init_args", None) or {})
        init_args.update(spec)
        return load(group, name), init_args, f"{short[:-1]} {name!r}"
    return None


def build(group: str, spec: Any) -> Any:
    """Instantiate a plugin from a config value.

    ``spec`` may be an instance already (returned as is), a registered name (``"cem"``), a
    mapping ``{"name": "cem", **init_args}``, or the jsonargparse form
    ``{"class_path": "pkg.mod.Class", "init_args": {...}}``.
    """
    short, _full, base = _group(group)
    if isinstance(spec, base):
        return spec
    if isinstance(spec, str):
        return load(group, spec)()
    parsed = _class_and_args(group, spec) if isinstance(spec, Mapping) else None
    if parsed is None:
        raise ValueError(
            f"cannot build a {short[:-1]} from {spec!r}: expected a registered name, "
            f"{{'name': ..., **init_args}} or {{'class_path': ..., 'init_args': {{...}}}}"
        )
    return _construct(*parsed)


def resolved_spec(group: str, spec: Any) -> dict[str, Any]:
    """What a plugin spec builds, independent of how it is written: ``{"class": "module.Class",
    "init_args": {...}}`` with every argument of the class's constructor, the defaults filled
    in, as JSON values (tuples as lists).

    A registered name, ``{"name": ..., **init_args}``, the same with an ``init_args`` mapping,
    and ``{"class_path": ..., "init_args": ...}`` of one class with the same values resolve
    alike, as do an argument of the class's own constructor given at its default and one left
    out (arguments it passes on through ``**kwargs`` are compared as given). Nothing is
    constructed.

    Raises:
        ValueError: ``spec`` is not one of those forms, or names an argument the class does not
            take (the message names it).
        UnknownPluginError, PluginLoadError, TypeError: as :func:`load` and :func:`build`.
    """
    import json

    short = _group(group)[0]
    if isinstance(spec, str):
        spec = {"name": spec}
    parsed = _class_and_args(group, spec) if isinstance(spec, Mapping) else None
    if parsed is None:
        raise ValueError(
            f"cannot resolve a {short[:-1]} from {spec!r}: expected a registered name, "
            f"{{'name': ..., **init_args}} or {{'class_path': ..., 'init_args': {{...}}}}"
        )
    cls, init_args, _what = parsed
    signature = inspect.signature(cls)
    try:
        bound = signature.bind(**init_args)
    except TypeError as exc:
        raise ValueError(f"{short[:-1]} {cls.__qualname__}: {exc}") from exc
    bound.apply_defaults()
    arguments: dict[str, Any] = {}
    for name, value in bound.arguments.items():
        kind = signature.parameters[name].kind
        if kind is inspect.Parameter.VAR_KEYWORD:
            arguments.update(value)  # passed on by keyword: as if named
        elif kind is not inspect.Parameter.VAR_POSITIONAL:  # keyword arguments bind no positionals
            arguments[name] = value
    return {"class": f"{cls.__module__}.{cls.__qualname__}", "init_args": json.loads(json.dumps(arguments, default=repr))}


def import_class_path(path: str) -> Any:
    """The object named by a dotted ``package.module.Attr`` path (errors name the path)."""
    import importlib

    module_name, _, attr = path.rpartition(".")
    if not module_name:
        raise ValueError(f"class_path {path!r} must be 'package.module.Class'")
    module = importlib.import_module(module_name)
    try:
        return getattr(module, attr)
    except AttributeError as exc:
        raise ValueError(f"class_path {path!r}: module {module_name!r} has no {attr!r}") from exc


def format_table(infos: list[PluginInfo]) -> str:
    """A plain-text table: group, name, target, distribution, version, status."""
    header = ("group", "name", "target", "distribution", "version", "status")
    rows = [header] + [(i.group, i.name, i.target, i.distribution, i.version, i.status) for i in infos]
    widths = [max(len(r[c]) for r in rows) for c in range(len(header))]
    lines = ["  ".join(cell.ljust(w) for cell, w in zip(r, widths)).rstrip() for r in rows]
    lines.insert(1, "  ".join("-" * w for w in widths))
    return "\n".join(lines)
