"""One registry for wamrt's plug-ins, in python-can's style: node kinds, skeleton sources, emulator plants.

Each group is named by its entry-point group and finds a plug-in by name in this order:

1. a built-in name (the tables below: ``"module:Class"`` and the ``"module:Struct"`` of its options),
2. an entry point of the group declared by an installed distribution (``[project.entry-points."wamrt.nodes"]``
   ``mykind = "mypkg.node:MyNode"``), for third parties,
3. ``package.module:Class`` given directly, for one's own.

A built-in's options live in a light module (``options.py`` of its package: no MuJoCo, no node module), so
that validating a configuration (:func:`wamrt.config.semantic_errors`, ``wamrt config check``) finds the
options of every built-in without importing the plug-in itself. A third-party plug-in is imported to find
its options (its class's ``Options``), as a plug-in installed on the machine; a ``package.module:Class`` that
only the configuration names is not imported by a check (a config file must not be a way to run code: ``kind =
"this:x"`` would print the Zen of Python): :meth:`Group.locate` finds its module without executing it, and its
class and options are checked when ``wamrt run`` hosts it (:func:`wamrt.config.semantic_errors` with
``import_plugins``), before any node starts.

This module imports nothing of wamrt's but the core; a group checks what it loads against the base class
its caller names (:class:`~wamrt.node.Node`, :class:`~wamrt.drivers.skeleton.source.SkeletonSource`, ...).
"""

from __future__ import annotations

import importlib
import importlib.machinery
import importlib.util
import sys
from dataclasses import dataclass
from importlib.metadata import entry_points
from typing import Any

import msgspec

from wamrt.errors import WamrtError


class PluginError(WamrtError):
    """A plug-in that cannot be found, cannot be loaded, or is not what its group expects."""


@dataclass(frozen=True)
class Builtin:
    """A built-in plug-in: where its class is and where its options are (both ``module:attribute``)."""

    target: str
    options: str | None = None  # None: the plug-in takes no options of its own
    # Node kinds only: the group whose member the node's `backend` names, the one used when `backend` is
    # unset, and the field of the node's options that holds the backend's own options (validated with them).
    backends: str | None = None
    default_backend: str | None = None
    backend_options: str | None = None


NODES_GROUP = "wamrt.nodes"
SKELETON_SOURCES_GROUP = "wamrt.skeleton_sources"
PLANTS_GROUP = "wamrt.plants"

BUILTIN_NODES: dict[str, Builtin] = {
    "system": Builtin("wamrt.nodes.system:SystemNode", "wamrt.nodes.options:SystemOptions"),
    "emulator": Builtin(
        "wamrt.backends.emulator.node:EmulatorNode",
        "wamrt.backends.emulator.options:EmulatorOptions",
        backends=PLANTS_GROUP,
        default_backend="mujoco",
    ),
    "wam": Builtin("wamrt.drivers.wam.node:WamNode", "wamrt.drivers.wam.options:WamOptions"),
    "intervention": Builtin(
        "wamrt.intervention.node:InterventionNode", "wamrt.intervention.options:InterventionOptions"
    ),
    "trajectories": Builtin("wamrt.trajectories.node:TrajectoriesNode", "wamrt.trajectories.options:StoreOptions"),
    "skeleton": Builtin(
        "wamrt.drivers.skeleton.node:SkeletonNode",
        "wamrt.drivers.skeleton.options:SkeletonOptions",
        backends=SKELETON_SOURCES_GROUP,
        default_backend="synthetic",
        backend_options="source",
    ),
    "learner": Builtin("wamrt.learning.node:LearnerNode", "wamrt.learning.options:LearnerOptions"),
}

BUILTIN_SKELETON_SOURCES: dict[str, Builtin] = {
    "synthetic": Builtin(
        "wamrt.backends.user.synthetic_source:SyntheticSource", "wamrt.backends.user.options:SyntheticOptions"
    ),
    "oni": Builtin("wamrt.drivers.skeleton.sources.oni:OniSource", "wamrt.drivers.skeleton.options:OniOptions"),
    "jsonl": Builtin("wamrt.drivers.skeleton.sources.jsonl:JsonlSource", "wamrt.drivers.skeleton.options:JsonlOptions"),
    "mcap": Builtin("wamrt.drivers.skeleton.sources.mcap_bag:McapSource", "wamrt.drivers.skeleton.options:McapOptions"),
    "rendered": Builtin(
        "wamrt.backends.user.rendered_source:RenderedSource", "wamrt.backends.user.options:RenderedOptions"
    ),
}

# A plant is built from the emulator node's own options (its model, scene, bottles, time step ...).
BUILTIN_PLANTS: dict[str, Builtin] = {
    "mujoco": Builtin(
        "wamrt.backends.emulator.mujoco_plant:MujocoPlantBackend", "wamrt.backends.emulator.options:EmulatorOptions"
    ),
    "kinematic": Builtin(
        "wamrt.backends.emulator.plant:JointDynamicsPlantBackend", "wamrt.backends.emulator.options:EmulatorOptions"
    ),
}


def import_target(target: str) -> Any:
    """The object a ``module:attribute`` (or ``module:Outer.Inner``) string names."""
    module_name, _, attr = target.partition(":")
    obj: Any = importlib.import_module(module_name)
    for part in attr.split("."):
        obj = getattr(obj, part)
    return obj


def module_found(name: str) -> bool:
    """Whether module *name* exists, found without executing any module (not even its parent packages, which
    :func:`importlib.util.find_spec` of a dotted name imports)."""
    parts = name.split(".")
    if not all(p.isidentifier() for p in parts):
        return False
    if name in sys.modules:
        return True
    try:
        spec = importlib.util.find_spec(parts[0])  # a top-level name: the finders look, nothing runs
        for i in range(1, len(parts)):
            if spec is None or spec.submodule_search_locations is None:
                return False
            spec = importlib.machinery.PathFinder.find_spec(".".join(parts[: i + 1]), spec.submodule_search_locations)
    except (ImportError, ValueError):
        return False
    return spec is not None


class Group:
    """One kind of plug-in: its entry-point group, what a member is called in messages, its built-ins."""

    def __init__(self, group: str, what: str, builtins: dict[str, Builtin]) -> None:
        self.group = group
        self.what = what
        self.builtins = builtins

    def known(self) -> str:
        """The names to suggest: the built-ins, and the other two ways."""
        return f"built-in: {', '.join(sorted(self.builtins))}; or a {self.group!r} entry point, or module:Class"

    def _entry_point(self, name: str) -> str | None:
        for ep in entry_points(group=self.group):
            if ep.name == name:
                return ep.value
        return None

    def target(self, name: str) -> str:
        """Where plug-in *name* is (``module:Class``), without importing it."""
        builtin = self.builtins.get(name)
        if builtin is not None:
            return builtin.target
        value = self._entry_point(name)
        if value is not None:
            return value
        if ":" not in name:
            raise PluginError(f"unknown {self.what} {name!r} ({self.known()})")
        return name

    def imported_by_checks(self, name: str) -> bool:
        """Whether checking a configuration may import plug-in *name*: a built-in (its light options module) or an
        entry point (a plug-in installed on this machine); not a ``module:Class`` the configuration names."""
        return name in self.builtins or self._entry_point(name) is not None

    def locate(self, name: str) -> str:
        """Where plug-in *name* is (``module:Class``), its module found without importing anything; raises
        :class:`PluginError` when it cannot be found."""
        target = self.target(name)
        module_name, _, attr = target.partition(":")
        if not attr or not module_found(module_name):
            raise PluginError(f"cannot find {self.what} {name!r}: no module {module_name!r}")
        return target

    def load(self, name: str, base: type[Any]) -> type[Any]:
        """The class of plug-in *name*, checked to be a subclass of *base* (an abstract class, typically)."""
        target = self.target(name)
        try:
            obj = import_target(target)
        except (ImportError, AttributeError) as err:
            raise PluginError(f"cannot load {self.what} {name!r} from {target}: {err}") from None
        if not (isinstance(obj, type) and issubclass(obj, base)):
            raise PluginError(f"{self.what} {name!r}: {target} is not a {base.__name__} class")
        return obj

    def options(self, name: str, base: type[Any] = object) -> type[msgspec.Struct] | None:
        """The options Struct of plug-in *name* (None: it takes none). A built-in's comes from its light options
        module; any other plug-in is loaded (and checked against *base*) for its ``Options``."""
        builtin = self.builtins.get(name)
        if builtin is not None:
            if builtin.options is None:
                return None
            try:
                opts = import_target(builtin.options)
            except (ImportError, AttributeError) as err:
                raise PluginError(f"cannot load the options of {self.what} {name!r}: {err}") from None
        else:
            opts = getattr(self.load(name, base), "Options", None)
            if opts is None:
                return None
        if not (isinstance(opts, type) and issubclass(opts, msgspec.Struct)):
            raise PluginError(f"{self.what} {name!r}: its options {opts!r} are not a msgspec Struct")
        return opts


NODES = Group(NODES_GROUP, "node kind", BUILTIN_NODES)
SKELETON_SOURCES = Group(SKELETON_SOURCES_GROUP, "skeleton source", BUILTIN_SKELETON_SOURCES)
PLANTS = Group(PLANTS_GROUP, "emulator plant", BUILTIN_PLANTS)
GROUPS: dict[str, Group] = {g.group: g for g in (NODES, SKELETON_SOURCES, PLANTS)}
