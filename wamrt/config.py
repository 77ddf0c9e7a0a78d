"""The wamrt configuration: one msgspec Struct per section, decoded from TOML.

Every field has a default, so ``wamrt run`` works without a file; a file only says what differs.
``load_config`` reports every problem at once, each with its path (``$.nodes[1].restart.policy: ...``).
"""

from __future__ import annotations

import os
import re
import stat
import tomllib
from pathlib import Path
from typing import Annotated, Any, Literal

import msgspec
from msgspec import UNSET, Meta, UnsetType

from wamrt.errors import ConfigError
from wamrt.validation import collect_errors

DEFAULT_ENDPOINT = "tcp/127.0.0.1:7447"
MAX_CONFIG_BYTES = 1 << 20
SOCKETCAND_PORT = 29536  # socketcand's own default: `wamrt emulate`'s first arm, a socketcand bus's port
# The WAM models wamrt knows, by libbarrett's names: 7-DOF with the wrist, 7-DOF with the gimbals, 4-DOF
# (what `wamrt.arm.models` works with; here so that the configuration can name them).
Model = Literal["wam7w", "wam7g", "wam4"]

Positive = Annotated[float, Meta(gt=0)]
NonNegative = Annotated[float, Meta(ge=0)]

# A key-expression chunk: no separators, wildcards or selector characters (zenoh key-expression rules).
_CHUNK = re.compile(r"[A-Za-z0-9_.\-]+")


def is_key_chunk(text: str) -> bool:
    """Whether *text* is a whole key chunk (a rig, arm or node name); "lab\\n" is not (``fullmatch``, not ``$``)."""
    return _CHUNK.fullmatch(text) is not None


class Section(msgspec.Struct, kw_only=True, forbid_unknown_fields=True):
    """Base of every config section: keyword-only, and unknown (misspelt) keys are errors."""


class ZenohConfig(Section):
    """How this process joins the zenoh network.

    Unset fields come from ``config_file`` when one is given (a zenoh JSON5 file, for routers, TLS and
    access control), else from wamrt's defaults: peer mode, listening on ``tcp/127.0.0.1:7447``,
    multicast and gossip scouting off.
    """

    mode: Literal["peer", "client", "router"] | UnsetType = UNSET
    listen: list[str] | UnsetType = UNSET
    connect: list[str] | UnsetType = UNSET
    multicast_scouting: bool | UnsetType = UNSET
    gossip_scouting: bool | UnsetType = UNSET
    lease_ms: Annotated[int, Meta(ge=100)] | UnsetType = UNSET
    config_file: str | None = None
    # Raw zenoh settings by config path, e.g. {"transport/unicast/lowlatency" = true}; applied last.
    options: dict[str, Any] = {}


class RestartPolicy(Section):
    """What the runtime does when a node raises (modelled on dora's restart_policy)."""

    policy: Literal["never", "on-failure"] = "on-failure"
    max_restarts: Annotated[int, Meta(ge=0)] = 5  # within window_s; one more and the node has failed for good
    window_s: Positive = 60.0
    delay_s: NonNegative = 0.5  # first back-off, doubled after each failure ...
    max_delay_s: NonNegative = 10.0  # ... up to this

    def __post_init__(self) -> None:
        if self.max_delay_s < self.delay_s:
            raise ValueError("max_delay_s must not be less than delay_s")


class NodeConfig(Section):
    """One node the daemon hosts: which kind, which backend, how it is supervised, its own options."""

    name: str
    kind: str
    backend: str | None = None
    enabled: bool = True
    critical: bool = True  # when it fails for good, the daemon exits non-zero (systemd restarts it)
    restart: RestartPolicy = msgspec.field(default_factory=RestartPolicy)
    stall_timeout_s: Positive = 2.0  # no heartbeat for this long: the node is reported stalled
    start_timeout_s: Positive = 10.0
    stop_timeout_s: Positive = 3.0
    options: dict[str, Any] = {}


class CanConfig(Section):
    """A CAN bus as python-can opens it: interface name, channel, bit rate, interface-specific options."""

    interface: str = "socketcand"
    channel: str = "can0"
    bitrate: int = 1_000_000
    options: dict[str, Any] = {}  # passed to can.Bus(), e.g. host / port for socketcand


class ArmConfig(Section):
    """One WAM arm of the rig and the CAN bus it is on."""

    name: str
    model: Model = "wam7w"
    can: CanConfig = msgspec.field(default_factory=CanConfig)


class RuntimeConfig(Section):
    """Process-wide settings of the daemon."""

    log_level: Literal["debug", "info", "warning", "error"] = "info"
    status_interval_s: Positive = 1.0  # node states and system status are published this often
    shutdown_timeout_s: Positive = 8.0  # keep below the unit's TimeoutStopSec
    state_dir: str | None = None  # default: $STATE_DIRECTORY (systemd) or ~/.local/state/wamrt
    switch_interval_s: Positive | None = None  # sys.setswitchinterval for processes hosting a control loop

    def resolved_state_dir(self) -> Path:
        if self.state_dir:
            return Path(self.state_dir)
        if env := os.environ.get("STATE_DIRECTORY"):
            return Path(env.split(":")[0])
        return Path.home() / ".local" / "state" / "wamrt"


def _default_nodes() -> list[NodeConfig]:
    return [NodeConfig(name="system", kind="system")]


class Config(Section):
    """The whole configuration of one wamrt process."""

    rig: str = "lab"
    zenoh: ZenohConfig = msgspec.field(default_factory=ZenohConfig)
    runtime: RuntimeConfig = msgspec.field(default_factory=RuntimeConfig)
    arms: list[ArmConfig] = []
    nodes: list[NodeConfig] = msgspec.field(default_factory=_default_nodes)


def semantic_errors(cfg: Config, *, import_plugins: bool = False) -> list[str]:
    """Problems that types alone cannot express: names, uniqueness, files, node kinds, backends, options.

    A node kind given as ``module:Class`` (neither built in nor an installed entry point) is imported, its class
    and options checked, only with *import_plugins* (the runtime, which hosts it anyway); otherwise its module is
    only found (:meth:`wamrt.plugins.Group.locate`) and :func:`unchecked_kinds` names it."""
    errors: list[str] = []
    if not is_key_chunk(cfg.rig):
        errors.append(f"$.rig: {cfg.rig!r} is not a valid key chunk (letters, digits, '_', '-', '.')")
    seen_arms: set[str] = set()
    for i, arm in enumerate(cfg.arms):
        if not is_key_chunk(arm.name):
            errors.append(f"$.arms[{i}].name: {arm.name!r} is not a valid key chunk")
        if arm.name in seen_arms:
            errors.append(f"$.arms[{i}].name: duplicate arm name {arm.name!r}")
        seen_arms.add(arm.name)
    seen_nodes: set[str] = set()
    for i, node in enumerate(cfg.nodes):
        where = f"$.nodes[{i}]"
        if not is_key_chunk(node.name):
            errors.append(f"{where}.name: {node.name!r} is not a valid key chunk")
        if node.name in seen_nodes:
            errors.append(f"{where}.name: duplicate node name {node.name!r}")
        seen_nodes.add(node.name)
        errors.extend(node_errors(node, cfg, where, import_plugins=import_plugins))
    errors.extend(_config_file_errors(cfg.zenoh.config_file))
    errors.extend(endpoint_errors(cfg))
    return errors


ENDPOINT = re.compile(r"^(?P<proto>[a-z][a-z0-9-]*)/(?P<addr>[^#?]+?)(?P<rest>[#?].*)?$")
PORT = re.compile(r":(?P<port>[0-9]+)$")
PORTED = {"tcp", "udp", "tls", "quic", "ws"}


def endpoint_error(endpoint: str) -> str | None:
    """Why *endpoint* is not a zenoh locator ``proto/host:port`` (None if it is one); unix sockets have a path."""
    m = ENDPOINT.match(endpoint)
    if m is None:
        return "not a zenoh endpoint (expected PROTOCOL/HOST:PORT, e.g. tcp/127.0.0.1:7447)"
    if m["proto"] not in PORTED:
        return None  # unixsock-stream/PATH, serial/..., vsock/...: zenoh checks those itself
    port = PORT.search(m["addr"])
    if port is None:
        return f"{m['proto']} endpoint without a port (expected {m['proto']}/HOST:PORT)"
    if not 0 < int(port["port"]) < 65536:
        return f"port {port['port']} is out of range (1-65535)"
    if not m["addr"][: port.start()]:
        return "no host before the port"
    return None


def endpoint_errors(cfg: Config) -> list[str]:
    """Cross-checks of the endpoints: zenoh's are locators, none listed twice, none both listened on and
    connected to (a daemon talking to itself); no two arms on one CAN bus (one socketcand host:port, one
    channel of one interface)."""
    errors: list[str] = []
    z = cfg.zenoh
    listen = [] if isinstance(z.listen, UnsetType) else z.listen
    connect = [] if isinstance(z.connect, UnsetType) else z.connect
    for name, eps in (("listen", listen), ("connect", connect)):
        seen: set[str] = set()
        for i, ep in enumerate(eps):
            if (why := endpoint_error(ep)) is not None:
                errors.append(f"$.zenoh.{name}[{i}]: {ep!r}: {why}")
            if ep in seen:
                errors.append(f"$.zenoh.{name}[{i}]: {ep!r} is listed twice")
            seen.add(ep)
    for i, ep in enumerate(connect):
        if ep in listen:
            errors.append(f"$.zenoh.connect[{i}]: {ep!r} is also a listen endpoint: the daemon would connect to itself")
    buses: dict[tuple[str, str], str] = {}
    for i, arm in enumerate(cfg.arms):
        opts = arm.can.options
        where = (
            f"{opts.get('host', '127.0.0.1')}:{opts.get('port', '?')}/{arm.can.channel}"
            if arm.can.interface == "socketcand"
            else arm.can.channel
        )
        bus = (arm.can.interface, where)
        if bus in buses:
            errors.append(
                f"$.arms[{i}].can: arm {arm.name!r} is on the same bus as arm {buses[bus]!r} "
                f"({arm.can.interface} {where}): each arm needs its own CAN bus"
            )
        buses.setdefault(bus, arm.name)
    return errors


def _config_file_errors(path: str | None) -> list[str]:
    if path is None:
        return []
    where = f"$.zenoh.config_file: {path!r}"
    if not os.path.exists(path):
        return [f"{where}: no such file"]
    if not os.path.isfile(path):
        return [f"{where}: not a regular file"]
    if not os.access(path, os.R_OK):
        return [f"{where}: not readable by this user"]
    return []


def missing_files(cfg: Config) -> list[str]:
    """Notes on the files a node's options name (a source's ``file``, a ``record`` target's directory) that this
    machine does not have: ``wamrt config check`` says so, but they are not errors, since a config is often
    written on one machine for another (the node itself fails with the path when it starts)."""
    notes = []
    for i, node in enumerate(cfg.nodes):
        tables = [("options", node.options)] + [
            (f"options.{k}", v) for k, v in node.options.items() if isinstance(v, dict)
        ]
        for where, table in tables:
            name = table.get("file")
            if isinstance(name, str) and not os.path.isfile(os.path.expanduser(name)):
                notes.append(f"$.nodes[{i}].{where}.file: {name!r} is not a file on this machine")
            target = table.get("record")
            parent = os.path.dirname(os.path.expanduser(target)) if isinstance(target, str) else ""
            if parent and not os.path.isdir(parent):
                notes.append(f"$.nodes[{i}].{where}.record: the directory {parent!r} does not exist on this machine")
    return notes


def unchecked_kinds(cfg: Config) -> list[str]:
    """The ``[[nodes]]`` whose kind a check without *import_plugins* did not import, so whose class and options it
    did not check (one line each, for ``wamrt config check`` to say so)."""
    from wamrt import plugins

    return [
        f"$.nodes[{i}].kind: {node.kind!r} is not imported by a check: its class and options are checked when "
        "`wamrt run` starts"
        for i, node in enumerate(cfg.nodes)
        if not plugins.NODES.imported_by_checks(node.kind)
    ]


def node_errors(node: NodeConfig, cfg: Config, where: str, *, import_plugins: bool = False) -> list[str]:
    """The problems of one ``[[nodes]]`` entry: its kind, its backend, its options (and the backend's options).

    A built-in kind is checked from the registry (:mod:`wamrt.plugins`) and its light options modules,
    without importing the node's module (no MuJoCo, no drivers); an entry point is imported for its class; a
    ``module:Class`` only with *import_plugins* (else its module is found without running it)."""
    from wamrt import plugins
    from wamrt.node import Node, NoOptions

    builtin = plugins.NODES.builtins.get(node.kind)
    if not import_plugins and not plugins.NODES.imported_by_checks(node.kind):
        try:
            plugins.NODES.locate(node.kind)
        except plugins.PluginError as err:
            return [f"{where}.kind: {err}"]
        return []
    try:
        cls = None if builtin is not None else plugins.NODES.load(node.kind, Node)
        options = (plugins.NODES.options(node.kind) if cls is None else cls.Options) or NoOptions
    except plugins.PluginError as err:
        return [f"{where}.kind: {err}"]
    errors = collect_errors(node.options, options, f"{where}.options")
    cross_check = getattr(options, "cross_check", None)
    if not errors and cross_check is not None:  # checks of the options against the rest of the config
        opts = msgspec.convert(node.options, options)
        errors.extend(f"{where}.options.{e}" for e in cross_check(opts, [a.name for a in cfg.arms]))
    if builtin is not None and builtin.backends is not None:
        group = plugins.GROUPS[builtin.backends]
        backend = node.backend or builtin.default_backend
        try:
            backend_options = group.options(backend) if backend is not None else None
        except plugins.PluginError as err:
            errors.append(f"{where}.backend: {err}")
        else:
            field = builtin.backend_options
            if field is not None and backend_options is not None and isinstance(node.options.get(field, {}), dict):
                errors.extend(collect_errors(node.options.get(field, {}), backend_options, f"{where}.options.{field}"))
    if cls is not None:
        if cls.backends and node.backend is not None and node.backend not in cls.backends:
            errors.append(
                f"{where}.backend: {node.backend!r} is not a backend of node kind {node.kind!r} "
                f"(choose from {', '.join(cls.backends)})"
            )
        errors.extend(f"{where}.{e}" if not e.startswith("$") else e for e in cls.check_config(node, cfg))
    return errors


def parse_config(data: dict[str, Any], source: str = "<config>") -> Config:
    """Validate decoded TOML data into a :class:`Config`; raises :class:`ConfigError` with every problem."""
    errors = collect_errors(data, Config)
    if errors:
        raise ConfigError(source, errors)
    cfg = msgspec.convert(data, Config, strict=True)
    errors = semantic_errors(cfg)
    if errors:
        raise ConfigError(source, errors)
    return cfg


def load_config(path: str | os.PathLike[str] | None) -> Config:
    """Load and validate a TOML config file; ``None`` gives the embedded defaults."""
    if path is None:
        return parse_config({}, "<defaults>")
    p = Path(path)
    try:
        st = p.stat()
        if not stat.S_ISREG(st.st_mode):  # a FIFO would block the read, a device (/dev/zero) never end it
            raise ConfigError(str(p), ["not a regular file"])
        if st.st_size > MAX_CONFIG_BYTES:
            raise ConfigError(str(p), [f"{st.st_size} bytes: larger than a config file can be ({MAX_CONFIG_BYTES})"])
        text = p.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise ConfigError(str(p), ["file not found"]) from None
    except (OSError, UnicodeDecodeError) as err:
        raise ConfigError(str(p), [f"cannot read: {err}"]) from None
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as err:
        raise ConfigError(str(p), [f"invalid TOML: {err}"]) from None
    return parse_config(data, str(p))
