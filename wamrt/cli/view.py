"""``wamrt view``: the running rig, live in Foxglove (the Foxglove WebSocket protocol, by foxglove-sdk).

The mapping from the rig's messages to what Foxglove shows is :mod:`wamrt.rig.view` (docs/view.md); here are
the session, the server and the loop: the views a message changes are published at once, the frame transforms
and the 3D scene at most ``--rate`` times a second, all of them again when a client subscribes and every
second (so a client that joins late sees the scene at once).
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import signal
import time
from typing import TYPE_CHECKING, Any

import msgspec

from wamrt import keys
from wamrt.errors import WamrtError

from .common import add_tool_options, float_range, port, tool_bus

if TYPE_CHECKING:
    import foxglove

INSTALL_HINT = "wamrt view needs foxglove-sdk: pip install 'wamrt[view]'"
REFRESH_S = 1.0  # everything is sent again this often


def _foxglove() -> Any:
    try:
        import foxglove
    except ImportError:
        raise WamrtError(INSTALL_HINT) from None
    return foxglove


class Channels:
    """The server's channels, made when first needed (a new arm's topics appear when it does)."""

    def __init__(self, fox: Any, context: foxglove.Context) -> None:
        from foxglove.channels import FrameTransformsChannel, SceneUpdateChannel

        from wamrt.rig.view import SCENE_TOPIC, TF_TOPIC

        self.fox, self.context = fox, context
        self.json: dict[str, Any] = {}
        self.tf = FrameTransformsChannel(TF_TOPIC, context=context)
        self.scene = SceneUpdateChannel(SCENE_TOPIC, context=context)
        self.enc = msgspec.json.Encoder()

    def channel(self, topic: str) -> Any:
        """The JSON channel of *topic*, advertised now if it was not yet."""
        from wamrt.rig.view import channel_spec, json_schema

        ch = self.json.get(topic)
        if ch is None:
            cls, name = channel_spec(topic)
            ch = self.json[topic] = self.fox.Channel(topic, schema=json_schema(cls, name), context=self.context)
        return ch

    def log(self, topic: str, view: msgspec.Struct) -> None:
        self.channel(topic).log(self.enc.encode(view))

    def close(self) -> None:
        for ch in [*self.json.values(), self.tf, self.scene]:
            ch.close()


def cmd_view(args: argparse.Namespace) -> int:
    fox = _foxglove()
    from wamrt.bus import Bus, Subscription
    from wamrt.messages import ArmState, BottleState, DirectionalPoint, InterventionState, SkeletonFrame
    from wamrt.rig.view import Viewer, arm_topic, to_frame_transforms, to_scene_update

    cfg, zcfg = tool_bus(args)
    rig = cfg.rig
    viewer = Viewer({a.name: a.model for a in cfg.arms}, task=args.task)

    async def main() -> int:
        loop = asyncio.get_running_loop()
        stop = asyncio.Event()
        wanted = asyncio.Event()  # a client subscribed: send everything again
        for sig in (signal.SIGINT, signal.SIGTERM):
            loop.add_signal_handler(sig, stop.set)

        from foxglove.websocket import ServerListener

        class Listener(ServerListener):
            def on_subscribe(self, client: Any, channel: Any) -> None:  # on a thread of the server's
                loop.call_soon_threadsafe(wanted.set)

        context = fox.Context()
        channels = Channels(fox, context)
        # Advertised from the start, so a client can subscribe before the rig speaks: the config's arms' (the
        # topics of another arm appear when it does).
        for topic in ("/skeleton", "/bottles", "/intervention"):
            channels.channel(topic)
        for arm in cfg.arms or []:
            for what in ("joints", "tool", "target", "tool_path", "commanded_path"):
                channels.channel(arm_topic(arm.name, what))
        try:
            server = fox.start_server(
                name=f"wamrt rig {rig}", host=args.host, port=args.port, context=context, server_listener=Listener()
            )
        except Exception as err:  # the SDK's own errors (address in use, cannot bind)
            raise WamrtError(f"cannot serve Foxglove on {args.host}:{args.port}: {err}") from None

        def publish_all() -> None:
            for topic, view in list(viewer.latest.items()):
                channels.log(topic, view)
            publish_frame()

        def publish_frame() -> None:
            now = time.time()
            channels.tf.log(to_frame_transforms(viewer.transforms(), now))
            channels.scene.log(to_scene_update(viewer.entities(), now))

        async def pump(sub: Subscription[Any]) -> None:
            async for r in sub:
                for topic, view in viewer.on_message(r.key, r.msg):
                    channels.log(topic, view)

        async def frames() -> None:
            period = 1.0 / args.rate
            next_refresh = loop.time()
            while True:
                with contextlib.suppress(TimeoutError):
                    async with asyncio.timeout(period):
                        await wanted.wait()
                if wanted.is_set() or loop.time() >= next_refresh:
                    wanted.clear()
                    publish_all()
                    next_refresh = loop.time() + REFRESH_S
                elif viewer.tf_dirty or viewer.scene_dirty:
                    publish_frame()

        try:
            async with await Bus.open(zcfg, "a zenoh session to the daemon") as bus:
                subs: list[Subscription[Any]] = [
                    bus.subscribe(keys.arm(rig, "*", "state"), ArmState, maxsize=64),
                    bus.subscribe(keys.arm(rig, "*", "target"), DirectionalPoint, maxsize=64),
                    bus.subscribe(keys.skeleton(rig, "frame"), SkeletonFrame, maxsize=8),
                    bus.subscribe(keys.scene(rig, "bottles"), BottleState, maxsize=8),
                    bus.subscribe(keys.intervention(rig), InterventionState, maxsize=16),
                ]
                print(
                    f"wamrt view: rig {rig!r} on ws://{args.host}:{server.port} "
                    "(Foxglove: Open connection → Foxglove WebSocket)",
                    flush=True,
                )
                tasks = [asyncio.create_task(pump(s)) for s in subs] + [asyncio.create_task(frames())]
                waiter = asyncio.create_task(stop.wait())
                try:
                    done, _ = await asyncio.wait([waiter, *tasks], return_when=asyncio.FIRST_COMPLETED)
                finally:
                    for t in [waiter, *tasks]:
                        t.cancel()
                    await asyncio.gather(waiter, *tasks, return_exceptions=True)
                for t in done:
                    failure = None if t is waiter else t.exception()
                    if failure is not None:
                        raise failure
        finally:
            channels.close()
            server.stop()
        return 0

    return asyncio.run(main())


def add_parsers(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    view = sub.add_parser("view", help="serve the running rig to Foxglove (WebSocket; docs/view.md)")
    view.add_argument("--host", default="127.0.0.1", help="address to bind (0.0.0.0: every interface)")
    view.add_argument("--port", type=port, default=8765, help="WebSocket port")
    view.add_argument(
        "--rate",
        type=float_range(0.0, 200.0, lo_open=True),
        default=20.0,
        help="frame transforms and 3D scene at most this often [Hz]",
    )
    view.add_argument(
        "--task",
        choices=["single", "dual"],
        default="single",
        help="the scene whose bottle spots are drawn until the emulator says where its bottles are "
        "(the intervention's task, once it speaks)",
    )
    add_tool_options(view)
    view.set_defaults(func=cmd_view)
