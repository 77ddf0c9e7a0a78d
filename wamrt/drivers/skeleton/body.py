"""A depth renderer of a posed body: what a Kinect v1 would see of the synthetic user.

The body is a union of capsules (neck, trunk, shoulder girdle, pelvis, arms, legs) and ellipsoids (head,
hands) built from a skeleton's joints; rays through each pixel (OpenNI's depth↔world rule, so a pixel's depth
converts back to the surface point exactly) are intersected analytically with each primitive inside its
projected bounding box, z-buffered over a cached background (back wall, floor, a table). The sensor model:
depth → disparity (baseline 7.5 cm), Gaussian disparity noise, quantisation to 1/8 px (≈ 14 mm steps at
2.2 m), readings lost at silhouette edges, the projector's shadow beside the body, a few random drop-outs,
range 0.5–8 m; uint16 millimetres, 0 = no reading. Seeded and deterministic.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from wamrt.messages import SkeletonFrame

from .camera import DepthCamera

BASELINE_M = 0.075  # IR emitter to depth camera (LDDIS)
SUBPIXEL = 8.0  # disparity steps per pixel
REQUIRED = (  # the joints a body is built from (all of JointName)
    "head", "neck", "torso", "left_shoulder", "right_shoulder", "left_elbow", "right_elbow", "left_hand",
    "right_hand", "left_hip", "right_hip",
)  # fmt: skip


@dataclass(frozen=True)
class Scene:
    """The room in the camera frame (the camera looks horizontally from ``camera_height``)."""

    camera_height: float = 1.4
    wall_z: float = 3.8
    table: tuple[float, float, float, float, float, float] | None = (-1.6, -0.75, -1.4, -0.65, 1.5, 2.3)
    noise_px: float = 0.07  # disparity noise (sd, px)
    edge_dropout: float = 0.5  # probability of losing a pixel at a depth edge
    random_dropout: float = 0.002
    shadow: bool = True
    min_range_m: float = 0.5
    max_range_m: float = 8.0

    @classmethod
    def draw(cls, rng: np.random.Generator, camera_height: float = 1.4) -> Scene:
        """A room with the back wall 3.5–4 m away."""
        return cls(camera_height=camera_height, wall_z=float(rng.uniform(3.5, 4.0)))


@dataclass(frozen=True)
class BodyShape:
    """Radii of the body's primitives (m)."""

    head: tuple[float, float, float] = (0.075, 0.105, 0.09)
    neck: float = 0.05
    trunk: float = 0.1  # two side-by-side capsules
    shoulders: float = 0.055
    pelvis: float = 0.09
    upper_arm: float = 0.045
    forearm: float = 0.036
    hand: float = 0.045
    thigh: float = 0.072
    shin: float = 0.05


def _joint_array(joints: SkeletonFrame | Mapping[str, object]) -> dict[str, np.ndarray]:
    if isinstance(joints, SkeletonFrame):
        out = {k: np.array([j.x, j.y, j.z]) for k, j in joints.joints.items()}
    else:
        out = {k: np.asarray(v, dtype=float)[:3] for k, v in joints.items()}
    missing = [k for k in REQUIRED if k not in out]
    if missing:
        raise KeyError(f"the body needs joints {', '.join(missing)}")
    return out


def primitives(joints: Mapping[str, np.ndarray], floor_y: float, shape: BodyShape | None = None) -> list[tuple]:
    """The body as ``("capsule", p0, p1, r)`` and ``("ellipsoid", centre, radii)`` primitives."""
    j = joints
    shape = shape or BodyShape()
    up = np.array([0.0, 1.0, 0.0])
    fwd = np.array([0.0, 0.0, -1.0])
    mid_sh = 0.5 * (j["left_shoulder"] + j["right_shoulder"])
    mid_hip = 0.5 * (j["left_hip"] + j["right_hip"])
    pelvis = 0.3 * (j["right_hip"] - j["left_hip"])
    out: list[tuple] = [
        ("ellipsoid", j["head"], np.array(shape.head)),
        ("capsule", j["neck"] - 0.02 * up, j["head"] - 0.06 * up, shape.neck),
        ("capsule", j["left_shoulder"], j["right_shoulder"], shape.shoulders),
        ("capsule", mid_hip - pelvis, mid_hip + pelvis, shape.pelvis),
    ]
    for side in ("left", "right"):
        top = mid_sh + 0.3 * (j[f"{side}_shoulder"] - mid_sh) - 0.05 * up
        bottom = mid_hip + 0.35 * (j[f"{side}_hip"] - mid_hip) + 0.06 * up
        out.append(("capsule", bottom, top, shape.trunk))
        out.append(("capsule", j[f"{side}_shoulder"], j[f"{side}_elbow"], shape.upper_arm))
        out.append(("capsule", j[f"{side}_elbow"], j[f"{side}_hand"], shape.forearm))
        out.append(("ellipsoid", j[f"{side}_hand"], np.full(3, shape.hand)))
        hip = j[f"{side}_hip"]
        ankle = np.array([hip[0], floor_y + 0.08, hip[2]])
        knee = 0.5 * (hip + ankle) + 0.03 * fwd
        out.append(("capsule", hip, knee, shape.thigh))
        out.append(("capsule", knee, ankle, shape.shin))
    return out


class BodyRenderer:
    """Renders depth frames of a posed body for *camera* in *scene*; ``seed`` fixes the sensor noise."""

    def __init__(
        self,
        camera: DepthCamera | None = None,
        scene: Scene | None = None,
        shape: BodyShape | None = None,
        seed: int = 0,
    ) -> None:
        camera = camera or DepthCamera()
        self.camera, self.scene, self.shape = camera, scene or Scene(), shape or BodyShape()
        w, h = camera.width, camera.height
        self._a = ((np.arange(w) / w - 0.5) * camera.xz_factor).astype(np.float64)  # ray x per column (z = 1)
        self._b = ((0.5 - np.arange(h) / h) * camera.yz_factor).astype(np.float64)  # ray y per row
        self._k = camera.fx * (640.0 / w) * BASELINE_M  # disparity in VGA pixels × depth (m), any resolution
        self._background = self._render_background()
        rng = np.random.default_rng([seed, 7])
        self._rng = rng
        self._normal = rng.standard_normal(2 * w * h).astype(np.float32)
        self._uniform = rng.random(2 * w * h).astype(np.float32)

    # -- geometry ------------------------------------------------------------------------------------

    def _render_background(self) -> np.ndarray:
        sc = self.scene
        a, b = self._a[None, :], self._b[:, None]
        depth = np.full((self.camera.height, self.camera.width), sc.wall_z, dtype=np.float64)
        with np.errstate(divide="ignore"):
            floor = np.where(b < 0.0, -sc.camera_height / np.minimum(b, -1e-12), np.inf)
        depth = np.minimum(depth, floor)
        if sc.table is not None:
            x0, x1, y0, y1, z0, z1 = sc.table
            with np.errstate(divide="ignore", invalid="ignore"):
                tx = np.sort(np.stack(np.broadcast_arrays(x0 / a, x1 / a)), axis=0)
                ty = np.sort(np.stack(np.broadcast_arrays(y0 / b, y1 / b)), axis=0)
            t_in = np.maximum(np.maximum(tx[0], ty[0]), z0)
            t_out = np.minimum(np.minimum(tx[1], ty[1]), z1)
            hit = (t_in <= t_out) & (t_in > 0)
            depth = np.where(hit, np.minimum(depth, t_in), depth)
        return depth.astype(np.float32)

    def _box(self, centre: np.ndarray, radius: float) -> tuple[int, int, int, int] | None:
        cam = self.camera
        z = centre[2] - radius
        if z < 0.1:
            return None
        u = (centre[0] / (centre[2] * cam.xz_factor) + 0.5) * cam.width
        v = (0.5 - centre[1] / (centre[2] * cam.yz_factor)) * cam.height
        ru = 1.2 * radius * cam.fx / z + 2.0
        rv = 1.2 * radius * cam.fy / z + 2.0
        return int(np.floor(v - rv)), int(np.ceil(v + rv)) + 1, int(np.floor(u - ru)), int(np.ceil(u + ru)) + 1

    def _patch(self, boxes: list[tuple[int, int, int, int] | None]) -> tuple[slice, slice] | None:
        if any(b is None for b in boxes):
            return None
        v0 = max(min(b[0] for b in boxes), 0)  # type: ignore[index]
        v1 = min(max(b[1] for b in boxes), self.camera.height)  # type: ignore[index]
        u0 = max(min(b[2] for b in boxes), 0)  # type: ignore[index]
        u1 = min(max(b[3] for b in boxes), self.camera.width)  # type: ignore[index]
        if v0 >= v1 or u0 >= u1:
            return None
        return slice(v0, v1), slice(u0, u1)

    @staticmethod
    def _sphere(a: np.ndarray, b: np.ndarray, dd: np.ndarray, c: np.ndarray, r: float) -> np.ndarray:
        dc = a * c[0] + b * c[1] + c[2]
        disc = dc * dc - dd * (c @ c - r * r)
        with np.errstate(invalid="ignore"):
            t = (dc - np.sqrt(disc)) / dd
        return np.where(disc >= 0.0, t, np.inf)

    def _capsule(self, a, b, dd, p0: np.ndarray, p1: np.ndarray, r: float) -> np.ndarray:
        w = p1 - p0
        length = float(np.linalg.norm(w))
        best = np.minimum(self._sphere(a, b, dd, p0, r), self._sphere(a, b, dd, p1, r))
        if length < 1e-6:
            return best
        m = w / length
        dm = a * m[0] + b * m[1] + m[2]
        pm = float(p0 @ m)
        o = -p0 + pm * m  # ray origin (0) relative to p0, across the axis
        od = a * o[0] + b * o[1] + o[2]
        qa = dd - dm * dm
        disc = od * od - qa * (o @ o - r * r)
        with np.errstate(invalid="ignore", divide="ignore"):
            t = (-od - np.sqrt(disc)) / qa
        s = t * dm - pm
        ok = (disc >= 0.0) & (qa > 1e-12) & (s >= 0.0) & (s <= length)
        return np.minimum(best, np.where(ok, t, np.inf))

    @staticmethod
    def _ellipsoid(a, b, c: np.ndarray, radii: np.ndarray) -> np.ndarray:
        ix, iy, iz = 1.0 / radii**2
        dd = a * a * ix + b * b * iy + iz
        dc = a * (c[0] * ix) + b * (c[1] * iy) + c[2] * iz
        cc = float(c[0] ** 2 * ix + c[1] ** 2 * iy + c[2] ** 2 * iz)
        disc = dc * dc - dd * (cc - 1.0)
        with np.errstate(invalid="ignore"):
            t = (dc - np.sqrt(disc)) / dd
        return np.where(disc >= 0.0, t, np.inf)

    def render_metres(self, joints: SkeletonFrame | Mapping[str, object]) -> np.ndarray:
        """Exact depth (float32 m, the z of the nearest surface) of the body in the scene, no sensor effects."""
        j = _joint_array(joints)
        depth = self._background.copy()
        for prim in primitives(j, -self.scene.camera_height, self.shape):
            if prim[0] == "capsule":
                _, p0, p1, r = prim
                sl = self._patch([self._box(p0, r), self._box(p1, r)])
            else:
                _, c, radii = prim
                sl = self._patch([self._box(c, float(np.max(radii)))])
            if sl is None:
                continue
            a = self._a[sl[1]][None, :]
            b = self._b[sl[0]][:, None]
            if prim[0] == "capsule":
                t = self._capsule(a, b, a * a + b * b + 1.0, p0, p1, r)
            else:
                t = self._ellipsoid(a, b, c, radii)
            np.minimum(depth[sl], t, out=depth[sl], casting="unsafe")
        return depth

    # -- the sensor ----------------------------------------------------------------------------------

    def _pool(self, pool: np.ndarray) -> np.ndarray:
        n = self.camera.width * self.camera.height
        k = int(self._rng.integers(0, n))
        return pool[k : k + n].reshape(self.camera.height, self.camera.width)

    def sensor(self, depth_m: np.ndarray) -> np.ndarray:
        """Kinect-like reading (uint16 mm) of an exact depth image: noise, quantisation, drop-outs."""
        sc = self.scene
        z = np.asarray(depth_m, dtype=np.float32)
        with np.errstate(divide="ignore"):
            disp = self._k / z
        disp += sc.noise_px * self._pool(self._normal)
        q = np.round(disp * SUBPIXEL) / SUBPIXEL
        with np.errstate(divide="ignore"):
            out = self._k / q
        lost = ~((out >= sc.min_range_m) & (out <= sc.max_range_m))
        edge = np.zeros(z.shape, dtype=bool)
        jump_h = np.abs(np.diff(z, axis=1)) > 0.1
        jump_v = np.abs(np.diff(z, axis=0)) > 0.1
        edge[:, 1:] |= jump_h
        edge[:, :-1] |= jump_h
        edge[1:] |= jump_v
        edge[:-1] |= jump_v
        u = self._pool(self._uniform)
        lost |= edge & (u < sc.edge_dropout)
        lost |= u > 1.0 - sc.random_dropout
        if sc.shadow:
            lost |= self._shadow(z)
        mm = np.round(out * 1000.0)
        mm[lost] = 0
        return mm.astype(np.uint16)

    def _shadow(self, z: np.ndarray) -> np.ndarray:
        """Background pixels the emitter cannot light: a band on the image's left of near objects."""
        near = z < self._background - 0.3
        if not near.any():
            return np.zeros_like(near)
        z_near = float(np.median(z[near]))
        z_far = float(np.median(self._background[near]))
        width = round(float(self._k * (1.0 / z_near - 1.0 / z_far)))
        shadow = np.zeros_like(near)
        for k in range(1, max(width, 0) + 1):
            shadow[:, :-k] |= near[:, k:]
        return shadow & ~near

    def render(self, joints: SkeletonFrame | Mapping[str, object]) -> np.ndarray:
        """A depth frame (H×W uint16 mm) of the body posed by *joints*; mirrored if the camera mirrors."""
        img = self.sensor(self.render_metres(joints))
        return img[:, ::-1].copy() if self.camera.mirror else img


def render_depth(
    joints: SkeletonFrame | Mapping[str, object],
    camera: DepthCamera | None = None,
    scene: Scene | None = None,
    seed: int = 0,
) -> np.ndarray:
    """One depth frame of a posed body (builds a :class:`BodyRenderer`; keep one for many frames)."""
    return BodyRenderer(camera, scene, seed=seed).render(joints)
