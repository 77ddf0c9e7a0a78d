"""``wamrt view``: the rig's messages as Foxglove sees them (wamrt.rig.view), and the server speaking the
Foxglove WebSocket protocol to a real client while a real daemon carries the messages."""

from __future__ import annotations

import asyncio
import json
import math
import signal
import struct
import subprocess
import sys

import msgspec
import numpy as np
import pytest

from wamrt.arm import kinematics
from wamrt.arm.params import SHOULDER_HEIGHT
from wamrt.messages import (
    ArmState,
    BottleState,
    DirectionalPoint,
    InterventionState,
    SkeletonFrame,
    SkeletonJoint,
)
from wamrt.rig import view
from wamrt.session import free_loopback_port

Q = [0.0, 0.6, 0.0, 1.8, 0.0, 0.7, 0.0]


def _matrix(t: view.Transform) -> np.ndarray:
    x, y, z, w = t.rotation.x, t.rotation.y, t.rotation.z, t.rotation.w
    m = np.eye(4)
    m[:3, :3] = [
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
    ]
    m[:3, 3] = t.translation.x, t.translation.y, t.translation.z
    return m


def _world_pose(transforms: list[view.Transform], frame: str) -> np.ndarray:
    by_child = {t.child: t for t in transforms}
    pose = np.eye(4)
    while frame != view.WORLD:
        t = by_child[frame]
        pose = _matrix(t) @ pose
        frame = t.parent
    return pose


@pytest.mark.parametrize(("arm", "model", "q"), [("arm1", "wam7w", Q), ("arm2", "wam7w", Q), ("arm1", "wam4", Q[:4])])
def test_frame_tree_puts_the_tool_where_the_kinematics_does(arm: str, model: str, q: list[float]) -> None:
    msg = ArmState(arm=arm, q=q)
    transforms = view.arm_transforms(msg, view.arm_model(msg))
    assert [t.child for t in transforms][:3] == [f"{arm}/base", f"{arm}/shoulder", f"{arm}/link1"]
    assert transforms[-1].child == f"{arm}/tool" and len(transforms) == 2 + len(q) + 1
    tool_robot = kinematics.fk(q, model)  # type: ignore[arg-type]
    tool_robot[2, 3] += SHOULDER_HEIGHT
    place = view.placement(arm)
    c, s = math.cos(place.yaw), math.sin(place.yaw)
    base = np.eye(4)
    base[:3, :3] = [[c, -s, 0], [s, c, 0], [0, 0, 1]]
    base[:3, 3] = place.pos
    np.testing.assert_allclose(_world_pose(transforms, f"{arm}/tool"), base @ tool_robot, atol=1e-9)
    # every link: the stick figure's points are the frames' origins
    points = view.arm_points(msg, view.arm_model(msg))
    for i in range(1, len(q) + 1):
        origin = _world_pose(transforms, f"{arm}/link{i}")[:3, 3]
        np.testing.assert_allclose([points[i + 1].x, points[i + 1].y, points[i + 1].z], origin, atol=1e-9)


def test_arm2_stands_across_the_table() -> None:
    p = view.placement("arm2")
    np.testing.assert_allclose(view.robot_to_world(p, (0.5, 0.2, 0.15)), (0.8, -0.2, 0.15), atol=1e-12)
    assert view.placement("arm9").pos == (0.0, 0.0, 0.0)


def test_model_from_the_config_or_the_joint_count() -> None:
    assert view.arm_model(ArmState(arm="a", q=Q)) == "wam7w"
    assert view.arm_model(ArmState(arm="a", q=Q[:4])) == "wam4"
    assert view.arm_model(ArmState(arm="a", q=Q), {"a": "wam7g"}) == "wam7g"
    assert view.arm_model(ArmState(arm="a")) is None
    only_base = view.arm_transforms(ArmState(arm="a", q=[0.0, 1.0]), None)  # no model: the base frames alone
    assert [t.child for t in only_base] == ["a/base", "a/shoulder"]


def test_tool_pose_is_the_drivers_position_with_the_fk_orientation() -> None:
    msg = ArmState(arm="arm1", q=Q, tool=[0.5, 0.1, 0.15], stamp=12.5)
    pose = view.tool_pose(msg, "wam7w")
    assert pose is not None
    assert (pose.position.x, pose.position.y, pose.position.z) == (0.5, 0.1, 0.15)
    assert pose.frame_id == "arm1/base" and pose.stamp == 12.5 and pose.orientation is not None
    tip = view.link_poses(Q, "wam7w")[-1]
    o = pose.orientation
    np.testing.assert_allclose(
        _matrix(view.Transform(parent="", child="", translation=pose.world, rotation=o))[:3, :3], tip[:3, :3], atol=1e-9
    )
    no_position = view.tool_pose(ArmState(arm="arm1", q=Q), "wam7w")
    assert no_position is not None and abs(no_position.position.z - tip[2, 3]) < 1e-12
    assert view.tool_pose(ArmState(arm="arm1"), None) is None


def test_quaternion_of_a_half_turn() -> None:
    q = view.quat(np.diag([-1.0, -1.0, 1.0]))
    assert (abs(q.x), abs(q.y), abs(q.z), abs(q.w)) == pytest.approx((0, 0, 1, 0))


def test_paths_grow_with_the_tool_and_restart_with_a_run() -> None:
    v = view.Viewer()
    for i in range(5):
        v.on_message("wamrt/t/arm/arm1/state", ArmState(arm="arm1", q=Q, tool=[0.5, 0.4 - 0.01 * i, 0.15]))
    v.on_message("wamrt/t/arm/arm1/state", ArmState(arm="arm1", q=Q, tool=[0.5, 0.36 - 0.0005, 0.15]))  # < 2 mm
    path = v.tool_paths["arm1"].view("arm1", "tool")
    assert len(path.points) == 5 and path.length_m == pytest.approx(0.04)
    out = dict(v.on_message("wamrt/t/arm/arm1/target", DirectionalPoint(x=0.5, y=0.3, z=0.15, seq=3)))
    assert out["/arm1/target"].seq == 3  # type: ignore[attr-defined]
    assert len(out["/arm1/commanded_path"].points) == 1  # type: ignore[attr-defined]
    v.on_message("wamrt/t/intervention/state", InterventionState(phase="execute"))
    assert len(v.tool_paths["arm1"].points) == 5  # not a new run
    out = dict(v.on_message("wamrt/t/intervention/state", InterventionState(phase="approach")))
    assert out["/arm1/tool_path"].points == [] and out["/arm1/commanded_path"].points == []  # type: ignore[attr-defined]
    assert out["/intervention"].phase == "approach"  # type: ignore[attr-defined]
    assert v.on_message("wamrt/t/somewhere/else", DirectionalPoint(x=0, y=0, z=0)) == []


def test_bottles_of_every_part_and_their_spots() -> None:
    parts = {
        "arm1": BottleState(scene="arm1", knocked=["C1"], count=1, positions={"C1": [0.6, 0.0, 0.035]}, stamp=3.0),
    }
    b = view.bottles_view(parts, "dual")
    by_name = {x.name: x for x in b.bottles}
    assert sorted(by_name) == ["C1", "C2", "D1", "D2"] and b.count == 1 and b.knocked == ["C1"]
    assert not by_name["C1"].standing and by_name["C1"].measured and by_name["C1"].position.x == 0.6
    assert by_name["D2"].standing and not by_name["D2"].measured
    assert (by_name["D2"].position.x, by_name["D2"].position.y) == pytest.approx((0.8, -0.2))
    colors = {e.id: e.shapes[0].color for e in view.bottle_entities(b)}
    assert colors["bottle/C1"] == view.KNOCKED and colors["bottle/D1"] == view.STANDING
    assert [x.name for x in view.bottles_view({}, "single").bottles] == ["C1", "D1"]


def test_skeleton_hands_and_where_they_are_drawn() -> None:
    msg = SkeletonFrame(
        source="synthetic",
        frame=7,
        stamp=1.0,
        joints={
            "right_hand": SkeletonJoint(x=0.1, y=-0.3, z=2.0),
            "left_hand": SkeletonJoint(x=-0.1, y=-0.3, z=2.0, confidence=0.0),
            "head": SkeletonJoint(x=0.0, y=0.3, z=2.1),
        },
        right_hand_raised=True,
    )
    s = view.skeleton_view(msg)
    assert s.right_hand is not None and s.right_hand.z == 2.0 and s.left_hand is None  # lost: no hand
    e = view.skeleton_entity(s)
    assert len(e.shapes) == 2 and view.RAISED in [x.color for x in e.shapes]
    # the hand 2 m in front of the camera, 0.3 m below it: 2 m towards the arm from the camera
    hand = view.camera_to_world((0.1, -0.3, 2.0))
    np.testing.assert_allclose(hand, np.add(view.CAMERA_POSITION, (-2.0, -0.1, -0.3)))


def test_scene_has_table_bottles_paths_arm_and_phase() -> None:
    v = view.Viewer()
    v.on_message("wamrt/t/arm/arm1/state", ArmState(arm="arm1", q=Q, tool=[0.5, 0.4, 0.15]))
    v.on_message("wamrt/t/arm/arm1/state", ArmState(arm="arm1", q=Q, tool=[0.5, 0.3, 0.15]))
    v.on_message("wamrt/t/intervention/state", InterventionState(phase="follow", index=41, points=100, holding=True))
    ids = {e.id: e for e in v.entities()}
    assert {"table", "bottle/C1", "bottle/D1", "arm1/links", "arm1/tool_path", "intervention"} <= set(ids)
    (line,) = ids["arm1/tool_path"].shapes
    assert line.kind == "line" and [(p.x, p.y) for p in line.points] == [(0.5, 0.4), (0.5, 0.3)]
    assert ids["intervention"].shapes[0].text == "follow  42/100  (holding: yes)"
    assert not v.scene_dirty


def test_every_json_channel_has_an_object_schema() -> None:
    for topic, (cls, name) in view.JSON_CHANNELS.items():
        schema = view.json_schema(cls, name)
        assert schema["title"] == name and schema["type"] == "object" and schema["properties"], topic
    assert view.channel_spec("/arm2/joints") == (view.Joints, "wamrt.view.Joints")
    with pytest.raises(KeyError):
        view.channel_spec("/arm2/elsewhere")


def test_foxglove_messages_carry_every_field() -> None:
    fm = pytest.importorskip("foxglove.messages")
    t = view.Transform(
        parent="world",
        child="arm1/base",
        translation=view.Vec3(x=1.0, y=2.0, z=3.0),
        rotation=view.Quat(x=0.0, y=0.0, z=1.0, w=0.0),
    )
    ts = fm.Timestamp(sec=10, nsec=500_000_000)
    by_hand = fm.FrameTransforms(
        transforms=[
            fm.FrameTransform(
                timestamp=ts,
                parent_frame_id="world",
                child_frame_id="arm1/base",
                translation=fm.Vector3(x=1.0, y=2.0, z=3.0),
                rotation=fm.Quaternion(x=0.0, y=0.0, z=1.0, w=0.0),
            )
        ]
    )
    assert view.to_frame_transforms([t], 10.5).encode() == by_hand.encode()
    pose = fm.Pose(position=fm.Vector3(x=0.1, y=0.2, z=0.3), orientation=fm.Quaternion(x=0.0, y=0.0, z=0.0, w=1.0))
    e = view.Entity(
        id="bottle/C1",
        shapes=[
            view.Shape(
                kind="cylinder",
                color=view.KNOCKED,
                position=view.Vec3(x=0.1, y=0.2, z=0.3),
                size=view.Vec3(x=1, y=1, z=2),
            )
        ],
    )
    c = view.KNOCKED
    expected = fm.SceneUpdate(
        entities=[
            fm.SceneEntity(
                timestamp=ts,
                frame_id="world",
                id="bottle/C1",
                cubes=[],
                cylinders=[
                    fm.CylinderPrimitive(
                        pose=pose,
                        size=fm.Vector3(x=1, y=1, z=2),
                        bottom_scale=1.0,
                        top_scale=1.0,
                        color=fm.Color(r=c.r, g=c.g, b=c.b, a=c.a),
                    )
                ],
                spheres=[],
                lines=[],
                texts=[],
            )
        ]
    )
    assert view.to_scene_update([e], 10.5).encode() == expected.encode()


# -- the server, end to end -------------------------------------------------------------------------------
def _frame(data: bytes) -> tuple[int, int, bytes]:
    """A messageData frame: opcode 1, subscription id (u32 LE), log time (u64 LE ns), payload."""
    assert data[0] == 1, f"opcode {data[0]}"
    sub, log_time = struct.unpack_from("<IQ", data, 1)
    return sub, log_time, data[13:]


def test_wamrt_view_serves_the_rig_to_a_foxglove_client(start_daemon) -> None:
    pytest.importorskip("foxglove")
    websockets = pytest.importorskip("websockets")
    from wamrt.bus import Bus
    from wamrt.config import ZenohConfig
    from wamrt.session import tool_config

    d = start_daemon()
    ws_port = free_loopback_port()
    proc = subprocess.Popen(
        [sys.executable, "-m", "wamrt", "view", "--port", str(ws_port), "--config", str(d.config)],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        assert proc.stdout is not None
        line = proc.stdout.readline()  # printed once the server listens and the session is open
        assert line.startswith("wamrt view: rig 'test' on ws://127.0.0.1:"), line + (
            proc.stderr.read() if proc.stderr else ""
        )
        asyncio.run(_client(websockets, ws_port, tool_config(ZenohConfig(), [d.endpoint]), Bus))
        proc.send_signal(signal.SIGTERM)  # a clean stop
        code, err = proc.wait(20), proc.stderr.read() if proc.stderr else ""
        assert code == 0 and "Callback failed" not in err and "Traceback" not in err, err
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(10)
    assert d.stop() == 0


ARM = ArmState(arm="arm1", phase="running", q=Q, qd=[0.0] * 7, tau=[0.1] * 7, tool=[0.5, 0.4, 0.15], seq=5, stamp=100.0)
SKELETON = SkeletonFrame(
    source="test", frame=3, stamp=101.0, joints={"right_hand": SkeletonJoint(x=0.1, y=-0.2, z=1.9)}
)
PHASE = InterventionState(phase="follow", index=10, points=100, seq=2, stamp=102.0)
BOTTLES = BottleState(
    knocked=["D1"], count=1, positions={"C1": [0.5, 0.0, 0.1], "D1": [0.55, -0.25, 0.035]}, stamp=103.0
)


PROTOCOLS = ["foxglove.sdk.v1", "foxglove.websocket.v1"]


async def _client(websockets, ws_port: int, zcfg, Bus) -> None:
    loop = asyncio.get_running_loop()
    deadline = loop.time() + 30.0
    # The protocol's subprotocol: foxglove.websocket.v1, renamed foxglove.sdk.v1 by later foxglove-sdk releases
    # (0.30 accepts that name only); the frames are the same.
    # close_timeout: the server does not answer a close frame (the client would wait 10 s for it)
    connect = websockets.connect(f"ws://127.0.0.1:{ws_port}", subprotocols=PROTOCOLS, close_timeout=0.5)
    async with connect as ws:
        assert ws.subprotocol in PROTOCOLS
        info = json.loads(await asyncio.wait_for(ws.recv(), 10))
        assert info["op"] == "serverInfo" and info["name"] == "wamrt rig test"
        channels: dict[str, dict] = {}
        subscribed: dict[int, str] = {}  # subscription id → topic
        since: dict[str, tuple[int, float]] = {}  # topic → its subscription id, when subscribed
        got: dict[str, bytes] = {}  # topic → the last payload
        ids = iter(range(1, 1_000_000))

        async def subscribe(topics: list[str]) -> None:
            subs = []
            for t in topics:
                if t in since:
                    await ws.send(json.dumps({"op": "unsubscribe", "subscriptionIds": [since[t][0]]}))
                sub = next(ids)
                subscribed[sub], since[t] = t, (sub, loop.time())
                subs.append({"id": sub, "channelId": channels[t]["id"]})
            await ws.send(json.dumps({"op": "subscribe", "subscriptions": subs}))

        async def receive_until(done, publish=None) -> None:
            """Take frames (advertise, messageData) until *done*(), publishing again every 0.2 s meanwhile."""
            published = -1.0
            while not done():
                now = loop.time()
                if now > deadline:
                    raise AssertionError(f"timed out: advertised {sorted(channels)}, got {sorted(got)}")
                if publish is not None and now - published >= 0.2:
                    publish()
                    published = now
                    # foxglove-sdk 0.30 may take a subscription made at once after the advertisement for one
                    # to an unknown channel: subscribed again, what has sent nothing for a second
                    if stale := [t for t, (_, at) in since.items() if t not in got and now - at > 1.0]:
                        await subscribe(stale)
                try:
                    data = await asyncio.wait_for(ws.recv(), 0.2)
                except TimeoutError:
                    continue
                if isinstance(data, bytes):
                    sub, _, payload = _frame(data)
                    got[subscribed[sub]] = payload
                    continue
                op = json.loads(data)
                if op["op"] == "advertise":
                    channels.update({c["topic"]: c for c in op["channels"]})
                    await subscribe([c["topic"] for c in op["channels"]])

        # advertised from the start: the scene, the frames, the rig-wide views
        await receive_until(lambda: {"/tf", "/scene", "/skeleton", "/bottles", "/intervention"} <= set(channels))
        assert (channels["/tf"]["schemaName"], channels["/tf"]["encoding"]) == ("foxglove.FrameTransforms", "protobuf")
        assert (channels["/scene"]["schemaName"], channels["/scene"]["encoding"]) == (
            "foxglove.SceneUpdate",
            "protobuf",
        )
        sk = channels["/skeleton"]
        assert (sk["schemaName"], sk["encoding"], sk["schemaEncoding"]) == ("wamrt.view.Skeleton", "json", "jsonschema")
        assert json.loads(sk["schema"])["properties"]["right_hand"]

        async with await Bus.open(zcfg, "a test session") as bus:
            pubs = [
                (bus.publisher("wamrt/test/arm/arm1/state", ArmState), ARM),
                (
                    bus.publisher("wamrt/test/arm/arm1/target", DirectionalPoint),
                    DirectionalPoint(x=0.5, y=0.39, z=0.15),
                ),
                (bus.publisher("wamrt/test/skeleton/frame", SkeletonFrame), SKELETON),
                (bus.publisher("wamrt/test/intervention/state", InterventionState), PHASE),
                (bus.publisher("wamrt/test/scene/bottles", BottleState), BOTTLES),
            ]

            def publish() -> None:
                for pub, msg in pubs:
                    pub.put(msg)

            wanted = {"/arm1/joints", "/arm1/tool", "/arm1/target", "/arm1/tool_path", "/skeleton", "/intervention"}
            wanted |= {"/bottles", "/tf"}

            def scene_has_all() -> bool:
                s = got.get("/scene", b"")
                return all(
                    x in s for x in (b"bottle/C1", b"bottle/D1", b"arm1/tool_path", b"skeleton", b"follow  11/100")
                )

            await receive_until(lambda: wanted <= set(got) and scene_has_all(), publish)

    joints = json.loads(got["/arm1/joints"])
    assert joints["q"] == Q and joints["seq"] == 5 and joints["model"] == "wam7w" and joints["names"][-1] == "j7"
    tool = json.loads(got["/arm1/tool"])
    assert tool["position"] == {"x": 0.5, "y": 0.4, "z": 0.15} and tool["frame_id"] == "arm1/base"
    assert json.loads(got["/arm1/target"])["position"] == {"x": 0.5, "y": 0.39, "z": 0.15}
    assert json.loads(got["/arm1/tool_path"])["points"] == [{"x": 0.5, "y": 0.4, "z": 0.15}]
    assert json.loads(got["/skeleton"])["right_hand"] == {"x": 0.1, "y": -0.2, "z": 1.9, "confidence": 1.0}
    assert msgspec.json.decode(got["/intervention"], type=InterventionState) == PHASE
    bottles = {b["name"]: b for b in json.loads(got["/bottles"])["bottles"]}
    assert bottles["D1"]["standing"] is False and bottles["C1"]["standing"] is True
    assert bottles["D1"]["position"] == {"x": 0.55, "y": -0.25, "z": 0.035}
    for frame in (b"arm1/base", b"arm1/link7", b"arm1/tool", b"camera"):
        assert frame in got["/tf"]
    assert {t: c["schemaName"] for t, c in channels.items() if t.startswith("/arm1/")} == {
        "/arm1/joints": "wamrt.view.Joints",
        "/arm1/tool": "wamrt.view.ToolPose",
        "/arm1/target": "wamrt.view.Target",
        "/arm1/tool_path": "wamrt.view.Path",
        "/arm1/commanded_path": "wamrt.view.Path",
    }


def test_without_foxglove_sdk_it_says_what_to_install() -> None:
    code = "import sys; sys.modules['foxglove'] = None; from wamrt.cli import main; sys.exit(main(['view']))"
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert r.returncode == 2 and r.stdout == ""
    assert r.stderr.strip() == "wamrt: error: wamrt view needs foxglove-sdk: pip install 'wamrt[view]'"
