"""Shared fixtures: loopback ports, config files, a daemon in its own process, a fake NOTIFY_SOCKET, a small
filesystem that can be filled up."""

from __future__ import annotations

import errno
import os
import shutil
import signal
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
from hypothesis import settings

from wamrt.config import Config, NodeConfig, RuntimeConfig
from wamrt.errors import WamrtError
from wamrt.rig import launch
from wamrt.rig.configs import driver_config, to_toml
from wamrt.session import free_loopback_port as free_port

# Property tests explore the same examples on every run: CI results do not depend on the seed of the day.
settings.register_profile("wamrt", derandomize=True, deadline=None)
settings.load_profile("wamrt")

TESTS = Path(__file__).parent

# `wamrt emulate` options for the real-time tests whose subject is not the heartbeat: SCHED_FIFO for the
# emulator's threads, and the emulated safety module's heartbeat timeout at 90 ms instead of 50 (the real
# module's is undocumented, under 100 ms). This 2-vCPU VM deschedules one vCPU for 40-60 ms about every
# 2 minutes (seen in the soak and in CI: the driver's loop stalls while every other thread sits idle); at
# 50 ms that idles the arm in whatever test is running then. The heartbeat itself is tested at 50 ms.
EMULATE_RT = ("--fifo", "70", "--heartbeat-ms", "90")


def driver_nodes(ports: dict[str, int], system: bool = False, **options: Any) -> str:
    """The ``[[nodes]]`` of a WAM driver daemon (:func:`wamrt.rig.configs.driver_config`, the one definition
    of the driver's node): one ``wam`` node per arm on the emulator's socketcand port *ports[arm]*, in a
    daemon of their own (nothing GIL-hungry next to their 500 Hz loops, docs/realtime.md); *options*: more
    of each node's options; *system*: a ``system`` node too."""
    cfg = driver_config("test", ports, system=system, **options)
    text = to_toml(cfg)
    return text[text.index("[runtime]") :]


HOST_KINDS = ("system", "user", "intervention", "trajectories", "learner")


def host_nodes(state: Path, kinds: tuple[str, ...] = HOST_KINDS) -> str:
    """The ``[runtime]`` and ``[[nodes]]`` of a host daemon keeping its store in *state*: of *kinds*, the
    system node, the synthetic user (``user``), the intervention FSM, the store and the learner."""
    nodes = [
        NodeConfig(name="user", kind="skeleton", backend="synthetic") if k == "user" else NodeConfig(name=k, kind=k)
        for k in kinds
    ]
    text = to_toml(Config(runtime=RuntimeConfig(state_dir=str(state)), nodes=nodes))
    return text[text.index("[runtime]") :]


sys.path.insert(0, str(TESTS))  # the test node kinds: helpers.nodes:Echo etc.


class NotifySocket(launch.NotifyListener):
    """The systemd notification socket a test daemon reports to (wamrt.rig.launch's), failing the test, not
    raising a WamrtError, when a message does not come."""

    def wait_for(
        self,
        key: str,
        value: str | None = None,
        timeout: float = 15.0,  # type: ignore[override]
        alive: subprocess.Popen[str] | None = None,
    ) -> dict[str, str]:
        """Receive until a datagram carries *key* (with *value*, if given); fail after *timeout*."""
        try:
            return super().wait_for(key, value, timeout, alive)
        except WamrtError as err:
            raise AssertionError(f"{err}; got {self.messages}") from None


@pytest.fixture
def notify_socket(tmp_path: Path) -> Iterator[NotifySocket]:
    ns = NotifySocket(tmp_path / "notify.sock")
    yield ns
    ns.close()


def config_text(
    port: int,
    rig: str = "test",
    nodes: str = "",
    extra: str = "",
    connect: tuple[str, ...] = (),
    zenoh: str = "",
    listen: bool = True,
) -> str:
    """A daemon's TOML listening on 127.0.0.1:*port* (with *listen* False: as its zenoh config file says)."""
    listen_line = f'listen = ["tcp/127.0.0.1:{port}"]\n' if listen else ""
    body = f'rig = "{rig}"\n{extra}\n[zenoh]\n{listen_line}{zenoh}\n'
    if connect:
        body += "connect = [" + ", ".join(f'"{e}"' for e in connect) + "]\n"
    if nodes:
        body += nodes
    return body


class Daemon:
    """``wamrt run`` in its own process, ready once it sent READY=1 to the fake notify socket."""

    def __init__(self, proc: subprocess.Popen[str], notify: NotifySocket, port: int, config: Path) -> None:
        self.proc = proc
        self.notify = notify
        self.port = port
        self.config = config
        self.endpoint = f"tcp/127.0.0.1:{port}"

    def stop(self, timeout: float = 20.0) -> int:
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGTERM)
        return self.proc.wait(timeout)

    def stderr(self) -> str:
        assert self.proc.stderr is not None
        return self.proc.stderr.read()


def env_for_child(**extra: str) -> dict[str, str]:
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([str(TESTS), env.get("PYTHONPATH", "")]).rstrip(os.pathsep)
    env.pop("WATCHDOG_USEC", None)
    env.pop("WATCHDOG_PID", None)
    env.update(extra)
    return env


@pytest.fixture
def start_daemon(tmp_path: Path, notify_socket: NotifySocket) -> Iterator:
    started: list[Daemon] = []

    def start(
        nodes: str = "",
        extra: str = "",
        rig: str = "test",
        command: tuple[str, ...] = ("run",),
        connect: tuple[str, ...] = (),
        zenoh: str = "",
        port: int | None = None,
        listen: bool = True,
        module: str = "wamrt",
        **env: str,
    ) -> Daemon:
        """``wamrt run`` (or another *command*, e.g. ``("emulate", ...)``) with a config on a free port (or
        on *port*: a daemon restarted where its peers expect it; *listen* False: no listen endpoint in the
        TOML, e.g. a zenoh client as its config file says; *module*: ``python -m MODULE`` runs the command,
        e.g. ``helpers.unit_sandbox``)."""
        port = port or free_port()
        cfg = tmp_path / f"wamrt-{port}.toml"
        text = config_text(port, rig=rig, nodes=nodes, extra=extra, connect=connect, zenoh=zenoh, listen=listen)
        cfg.write_text(text)
        argv = [*command, "--config", str(cfg)]
        if command[0] == "emulate":
            argv += ["--listen", f"tcp/127.0.0.1:{port}"]
        try:
            child = launch.spawn(
                argv,
                name=f"wamrt {command[0]}",
                module=module,
                env=env_for_child(**env),
                notify=notify_socket,
                ready_timeout=15.0,
                stdout=subprocess.PIPE,
                stderr=subprocess.PIPE,
            )
        except WamrtError as err:
            raise AssertionError(f"daemon did not become ready: {err}") from None
        d = Daemon(child.proc, notify_socket, port, cfg)
        started.append(d)
        return d

    yield start
    for d in started:
        if d.proc.poll() is None:
            d.proc.kill()
            d.proc.wait(10)


class SmallFilesystem:
    """A real tmpfs of a few hundred KiB, mounted for one test: :meth:`fill` makes every write fail with
    ENOSPC ("No space left on device"), :meth:`free` gives the space back."""

    def __init__(self, path: Path) -> None:
        self.path = path
        self._filler = path / ".filler"

    def fill(self) -> None:
        fd = os.open(self._filler, os.O_WRONLY | os.O_CREAT | os.O_APPEND)
        try:
            for size in (65536, 4096, 512, 1):  # down to the last byte
                while True:
                    try:
                        os.write(fd, b"\0" * size)
                    except OSError as err:
                        assert err.errno == errno.ENOSPC, err
                        break
        finally:
            os.close(fd)

    def free(self) -> None:
        self._filler.unlink(missing_ok=True)


@pytest.fixture
def small_fs(tmp_path: Path) -> Iterator[SmallFilesystem]:
    """Skips (with the reason) where tmpfs cannot be mounted: not root, no CAP_SYS_ADMIN, no mount(8)."""
    mnt = tmp_path / "small"
    mnt.mkdir()
    if shutil.which("mount") is None:
        pytest.skip("no mount(8) here: a full disk needs a small tmpfs")
    done = subprocess.run(
        ["mount", "-t", "tmpfs", "-o", "size=512k,mode=0755", "tmpfs", str(mnt)], capture_output=True, text=True
    )
    if done.returncode != 0:
        pytest.skip(f"cannot mount a small tmpfs for the full-disk test: {done.stderr.strip()}")
    try:
        yield SmallFilesystem(mnt)
    finally:
        subprocess.run(["umount", "-l", str(mnt)], capture_output=True)


def pytest_sessionstart(session: pytest.Session) -> None:
    """Compile the learners' numba kernels once (about 14 s on a fresh checkout, then on-disk cache loads of
    about 2 s), so no test's first experiment spends its time limit compiling."""
    from wamrt.learning.experiments import warm_up

    warm_up()
