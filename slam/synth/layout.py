"""Procedural houses: rooms in a row joined by corridors, furnished with class-typical objects built from primitives.

World frame: metres, z up, floor at z = 0; room i spans x in [x0_i, x0_i + W_i], y in [-D_i/2, D_i/2],
and corridors join the rooms along y = 0. Every triangle carries a material (texture), a tint
(per-instance colour variation), a texture mapping (planar, per triangle), an instance id (0 for
walls, floor and ceiling) and a class id (see CLASSES). Furniture keeps a walk zone in each room
free for the camera path (two touching loops around the room centre and a strip to the doors).

Class-typical sizes and arrangements (chairs around a table, pillows on a bed or sofa, a monitor
on a desk, a lamp on a night stand, a tv on a dresser) are data of this module, not tunables.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from slam.synth.textures import TextureAtlas

# Class ids written to the class masks. 1..19: the 19 SUN RGB-D classes the thesis detects.
CLASSES: list[str] = [
    "void", "bathtub", "bed", "bookshelf", "box", "chair", "counter", "desk", "door", "dresser",
    "garbage bin", "lamp", "monitor", "night stand", "pillow", "sink", "sofa", "table", "tv",
    "toilet", "wall", "floor", "ceiling", "picture",
]  # fmt: skip
CLASS_ID = {name: i for i, name in enumerate(CLASSES)}


def rot_z(yaw_rad: float) -> np.ndarray:
    c, s = np.cos(yaw_rad), np.sin(yaw_rad)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


@dataclass
class ObjectInfo:
    """One object instance: class, room and its oriented 3D box (world, metres)."""

    instance_id: int
    class_name: str
    room: int
    box_centre_m: np.ndarray  # (3,)
    box_size_m: np.ndarray  # (3,) extents along the box's own axes
    box_rotation: np.ndarray  # (3,3) columns = box axes in the world
    centroid_m: np.ndarray | None = None  # area-weighted surface centroid, filled by finish()


@dataclass
class Room:
    index: int
    kind: str
    x0_m: float
    width_m: float
    depth_m: float
    height_m: float
    openings: list[str] = field(default_factory=list)  # "east", "west"
    wall_items: dict = field(default_factory=dict)  # wall -> [(start, end, height)] along it, m

    @property
    def centre_xy(self) -> np.ndarray:
        return np.array([self.x0_m + self.width_m / 2, 0.0])


class MeshBuilder:
    """Accumulates triangles with their per-triangle attributes."""

    def __init__(self) -> None:
        self.V: list[np.ndarray] = []
        self.F: list[np.ndarray] = []
        self.attrs: dict[str, list[np.ndarray]] = {k: [] for k in ("mat", "tint", "u", "v", "inst", "cls")}
        self.nv = 0
        self.starts: list[int] = []  # first vertex of each block of triangles

    def add(self, V: np.ndarray, F: np.ndarray, mat: int, tint, u_axes: np.ndarray, v_axes: np.ndarray, inst: int, cls: int) -> None:
        """V (n,3) world, F (m,3), u_axes/v_axes (m,4) texel mapping: u = V . a[:3] + a[3]."""
        m = len(F)
        self.starts.append(self.nv)
        self.V.append(np.asarray(V, np.float64))
        self.F.append(np.asarray(F, np.int64) + self.nv)
        self.nv += len(V)
        self.attrs["mat"].append(np.full(m, mat, np.int32))
        self.attrs["tint"].append(np.tile(np.asarray(tint, np.float32), (m, 1)))
        self.attrs["u"].append(np.asarray(u_axes, np.float64))
        self.attrs["v"].append(np.asarray(v_axes, np.float64))
        self.attrs["inst"].append(np.full(m, inst, np.int32))
        self.attrs["cls"].append(np.full(m, cls, np.int32))

    def copy_block(self, j: int, shift_m: np.ndarray, inst: int) -> None:
        """Append block j moved by shift_m (3,), its textures moving with it, as instance `inst`."""
        shift_m = np.asarray(shift_m, np.float64)
        a = {k: v[j] for k, v in self.attrs.items()}
        # u = p . a[:3] + a[3] holds for the moved points p + shift when a[3] drops by a[:3] . shift
        u, v = a["u"].copy(), a["v"].copy()
        u[:, 3] -= u[:, :3] @ shift_m
        v[:, 3] -= v[:, :3] @ shift_m
        m = len(self.F[j])
        self.starts.append(self.nv)
        self.V.append(self.V[j] + shift_m)
        self.F.append(self.F[j] - self.starts[j] + self.nv)
        self.nv += len(self.V[j])
        self.attrs["mat"].append(a["mat"].copy())
        self.attrs["tint"].append(a["tint"].copy())
        self.attrs["u"].append(u)
        self.attrs["v"].append(v)
        self.attrs["inst"].append(np.full(m, inst, np.int32))
        self.attrs["cls"].append(a["cls"].copy())


@dataclass
class SceneMesh:
    """The whole house as one triangle soup plus per-triangle attributes."""

    vertices_m: np.ndarray  # (n,3) float64 world
    triangles: np.ndarray  # (m,3) int64
    material: np.ndarray  # (m,) int32 index into the atlas
    tint: np.ndarray  # (m,3) float32 colour multiplier
    u_axes: np.ndarray  # (m,4) texel coordinate u = p . u[:3] + u[3]
    v_axes: np.ndarray  # (m,4)
    instance: np.ndarray  # (m,) int32, 0 = structure
    class_id: np.ndarray  # (m,) int32


@dataclass
class House:
    rooms: list[Room]
    corridors: list[tuple[float, float]]  # (x_start, x_end) of each corridor along y = 0
    corridor_width_m: float
    objects: list[ObjectInfo]
    mesh: SceneMesh
    atlas: np.ndarray  # (M,S,S,3) uint8
    material_repeat_m: np.ndarray  # (M,)
    material_names: list[str]
    changes: list = field(default_factory=list)  # changes.ObjectChange of this session (none in session 1)


# ---------------------------------------------------------------- primitives (local frame)


def _quad(p0, pu, pv):
    """A rectangle from corner p0 spanned by vectors pu, pv (two triangles)."""
    p0, pu, pv = map(np.asarray, (p0, pu, pv))
    V = np.array([p0, p0 + pu, p0 + pu + pv, p0 + pv], np.float64)
    F = np.array([[0, 1, 2], [0, 2, 3]])
    return V, F


def _box(size, centre=(0.0, 0.0, 0.0), skip=()):
    """Axis-aligned box faces as (V, F, face_axes) with face_axes the (u, v) edge directions."""
    sx, sy, sz = np.asarray(size, float) / 2
    c = np.asarray(centre, float)
    faces = {
        "+x": ([sx, -sy, -sz], [0, 2 * sy, 0], [0, 0, 2 * sz]),
        "-x": ([-sx, sy, -sz], [0, -2 * sy, 0], [0, 0, 2 * sz]),
        "+y": ([sx, sy, -sz], [-2 * sx, 0, 0], [0, 0, 2 * sz]),
        "-y": ([-sx, -sy, -sz], [2 * sx, 0, 0], [0, 0, 2 * sz]),
        "+z": ([-sx, -sy, sz], [2 * sx, 0, 0], [0, 2 * sy, 0]),
        "-z": ([-sx, sy, -sz], [2 * sx, 0, 0], [0, -2 * sy, 0]),
    }
    out = []
    for name, (p0, pu, pv) in faces.items():
        if name in skip:
            continue
        V, F = _quad(c + np.array(p0), np.array(pu, float), np.array(pv, float))
        out.append((V, F))
    return out


def _cylinder(radius_bottom, radius_top, height, z0=0.0, segments=16, cap_top=True, cap_bottom=True):
    ang = np.linspace(0, 2 * np.pi, segments + 1)[:-1]
    ring_b = np.stack([radius_bottom * np.cos(ang), radius_bottom * np.sin(ang), np.full(segments, z0)], 1)
    ring_t = np.stack([radius_top * np.cos(ang), radius_top * np.sin(ang), np.full(segments, z0 + height)], 1)
    V = np.concatenate([ring_b, ring_t, [[0, 0, z0], [0, 0, z0 + height]]])
    F = []
    for i in range(segments):
        j = (i + 1) % segments
        F += [[i, j, segments + j], [i, segments + j, segments + i]]
        if cap_bottom:
            F.append([2 * segments, j, i])
        if cap_top:
            F.append([2 * segments + 1, segments + i, segments + j])
    return V, np.array(F)


def _ellipsoid(radii, stacks=6, slices=10):
    rx, ry, rz = radii
    V = [[0, 0, -rz]]
    for i in range(1, stacks):
        phi = -np.pi / 2 + np.pi * i / stacks
        for j in range(slices):
            th = 2 * np.pi * j / slices
            # a squarish profile (power < 1) makes cushions look like cushions
            c, s = np.cos(phi), np.sin(phi)
            cp = np.sign(c) * abs(c) ** 0.6
            sp = np.sign(s) * abs(s) ** 1.0
            V.append([rx * cp * np.sign(np.cos(th)) * abs(np.cos(th)) ** 0.6,
                      ry * cp * np.sign(np.sin(th)) * abs(np.sin(th)) ** 0.6, rz * sp])  # fmt: skip
    V.append([0, 0, rz])
    V = np.array(V, float)
    F = []
    top = len(V) - 1
    for j in range(slices):
        F.append([0, 1 + (j + 1) % slices, 1 + j])
    for i in range(stacks - 2):
        for j in range(slices):
            a = 1 + i * slices + j
            b = 1 + i * slices + (j + 1) % slices
            F += [[a, b, b + slices], [a, b + slices, a + slices]]
    base = 1 + (stacks - 2) * slices
    for j in range(slices):
        F.append([top, base + j, base + (j + 1) % slices])
    return V, np.array(F)


def _planar_axes(V: np.ndarray, F: np.ndarray, texels_per_m: float, offset: np.ndarray, face_u=None, face_v=None):
    """Per-triangle texture axes: along given face edges, else a projection chosen by the normal."""
    m = len(F)
    if face_u is not None:
        ua = np.tile(face_u / np.linalg.norm(face_u), (m, 1))
        va = np.tile(face_v / np.linalg.norm(face_v), (m, 1))
    else:
        n = np.cross(V[F[:, 1]] - V[F[:, 0]], V[F[:, 2]] - V[F[:, 0]])
        dom = np.argmax(np.abs(n), axis=1)
        axes = np.eye(3)
        ua = np.where((dom == 0)[:, None], axes[1], axes[0])
        va = np.where((dom == 2)[:, None], axes[1], axes[2])
    u = np.concatenate([ua * texels_per_m, np.full((m, 1), offset[0])], 1)
    v = np.concatenate([va * texels_per_m, np.full((m, 1), offset[1])], 1)
    return u, v


def _world_axes(axes_local: np.ndarray, R: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Texel mapping a.p_local + o expressed for world points p_world = R p_local + t."""
    a_w = axes_local[:, :3] @ R.T
    o_w = axes_local[:, 3] - a_w @ t
    return np.concatenate([a_w, o_w[:, None]], 1)


class ObjectBuilder:
    """Builds one object instance in its local frame (x right, y forward/out of the wall, z up)."""

    def __init__(self, house: "HouseBuilder", class_name: str, R: np.ndarray, t: np.ndarray, room: int) -> None:
        self.h = house
        self.cls = CLASS_ID[class_name]
        self.class_name = class_name
        self.inst = house.next_instance()
        self.R, self.t, self.room = R, t, room
        self.local_pts: list[np.ndarray] = []

    def _emit(self, V, F, mat, tint, face_u=None, face_v=None, fit_origin=None):
        """Add triangles; with `fit_origin` the texture is stretched once over face_u x face_v."""
        V = np.asarray(V, float)
        S = self.h.atlas.size
        if fit_origin is not None:
            ua = np.asarray(face_u, float) / np.dot(face_u, face_u) * (S - 1)
            va = np.asarray(face_v, float) / np.dot(face_v, face_v) * (S - 1)
            m = len(F)
            u = np.tile(np.append(ua, -ua @ fit_origin), (m, 1))
            v = np.tile(np.append(va, -va @ fit_origin), (m, 1))
        else:
            tpm = S / self.h.atlas.materials[mat].repeat_m
            off = self.h.rng.uniform(0, S, 2)
            u, v = _planar_axes(V, F, tpm, off, face_u, face_v)
        self.local_pts.append(V)
        Vw = V @ self.R.T + self.t
        self.h.mesh.add(Vw, F, mat, tint, _world_axes(u, self.R, self.t), _world_axes(v, self.R, self.t), self.inst, self.cls)

    def box(self, size, centre, mat, tint, skip=(), sub_R=None):
        for V, F in _box(size, centre, skip):
            pu, pv = V[1] - V[0], V[3] - V[0]
            if sub_R is not None:
                c = np.asarray(centre, float)
                V = (V - c) @ sub_R.T + c
                pu, pv = sub_R @ pu, sub_R @ pv
            self._emit(V, F, mat, tint, pu, pv)

    def mesh(self, V, F, mat, tint):
        self._emit(V, F, mat, tint)

    def finish(self) -> ObjectInfo:
        pts = np.concatenate(self.local_pts)
        lo, hi = pts.min(0), pts.max(0)
        centre_local = (lo + hi) / 2
        info = ObjectInfo(
            instance_id=self.inst,
            class_name=self.class_name,
            room=self.room,
            box_centre_m=self.R @ centre_local + self.t,
            box_size_m=hi - lo,
            box_rotation=self.R.copy(),
        )
        self.h.objects.append(info)
        return info


# ---------------------------------------------------------------- furniture (local frames)


class Furnisher:
    """Class-typical furniture groups. Each group is built in a local frame whose origin is on
    the wall at the group's left end, x along the wall, y out of the wall, z up; returns its
    footprint (width along the wall, depth from the wall, height)."""

    def __init__(self, hb: "HouseBuilder") -> None:
        self.hb = hb
        self.rng = hb.rng
        a = hb.atlas
        self.m = {
            "wood": [a.add("wood") for _ in range(3)],
            "fabric": [a.add("fabric") for _ in range(4)],
            "plain": [a.add("plain", contrast=0.05) for _ in range(2)],
            "books": [a.add("books") for _ in range(2)],
            "cardboard": [a.add("cardboard")],
            "screen": [a.add("screen") for _ in range(2)],
        }

    def mat(self, family: str) -> int:
        lst = self.m[family]
        return lst[int(self.rng.integers(0, len(lst)))]

    def tint(self, spread: float = 0.25) -> np.ndarray:
        return (1.0 + self.rng.uniform(-spread, spread, 3)).astype(np.float32)

    def obj(self, cls: str, R_group, t_group, x, y, yaw=0.0, z=0.0):
        R = R_group @ rot_z(yaw)
        t = t_group + R_group @ np.array([x, y, z])
        return ObjectBuilder(self.hb, cls, R, t, self.hb.room_index)

    def u(self, lo, hi):
        return float(self.rng.uniform(lo, hi))

    # --- single objects (local origin at the object's footprint centre on the floor) ----------

    def night_stand(self, o: ObjectBuilder, w, d, h):
        wood, tint = self.mat("wood"), self.tint()
        o.box((w, d, h - 0.06), (0, 0, (h - 0.06) / 2 + 0.06), wood, tint)
        for k in range(4):  # legs
            o.box((0.04, 0.04, 0.06), (((k % 2) - 0.5) * (w - 0.06), ((k // 2) - 0.5) * (d - 0.06), 0.03), wood, tint * 0.6)
        o.box((w - 0.06, 0.015, (h - 0.06) * 0.35), (0, d / 2 + 0.007, h * 0.68), wood, tint * 0.8)  # drawer
        o.box((0.05, 0.02, 0.02), (0, d / 2 + 0.02, h * 0.68), self.mat("plain"), np.float32([0.3, 0.3, 0.3]))
        return o.finish()

    def lamp(self, o: ObjectBuilder, base_z: float, tall: bool):
        metal, shade_mat = self.mat("plain"), self.mat("fabric")
        h_pole = self.u(1.2, 1.5) if tall else self.u(0.25, 0.35)
        Vb, Fb = _cylinder(0.12 if tall else 0.08, 0.1 if tall else 0.07, 0.03, base_z, 12)
        o.mesh(Vb, Fb, metal, self.tint(0.1) * 0.5)
        Vp, Fp = _cylinder(0.015, 0.015, h_pole, base_z + 0.03, 8)
        o.mesh(Vp, Fp, metal, self.tint(0.1) * 0.6)
        r_b, r_t = (0.22, 0.15) if tall else (0.15, 0.1)
        h_s = 0.25 if tall else 0.18
        Vs, Fs = _cylinder(r_b, r_t, h_s, base_z + 0.03 + h_pole - h_s * 0.5, 16, cap_top=False, cap_bottom=False)
        o.mesh(Vs, Fs, shade_mat, self.tint(0.3) * 1.1)
        return o.finish()

    def pillow(self, o: ObjectBuilder, w, d, h):
        V, F = _ellipsoid((w / 2, d / 2, h / 2))
        V[:, 2] += h / 2
        o.mesh(V, F, self.mat("fabric"), self.tint(0.3))
        return o.finish()

    def bed(self, o: ObjectBuilder, w, L, h):
        wood, fab = self.mat("wood"), self.mat("fabric")
        o.box((w, L, 0.25), (0, L / 2, 0.2), wood, self.tint())  # frame
        o.box((w - 0.04, L - 0.06, h - 0.32), (0, L / 2 + 0.01, 0.32 + (h - 0.32) / 2), self.mat("plain"), self.tint(0.1))  # mattress
        o.box((w + 0.02, L * 0.7, 0.06), (0, L * 0.65, h + 0.02), fab, self.tint())  # duvet
        o.box((w, 0.06, 1.0), (0, 0.03, 0.5), wood, self.tint())  # headboard
        for k in range(4):
            o.box((0.06, 0.06, 0.08), (((k % 2) - 0.5) * (w - 0.06), 0.04 + (k // 2) * (L - 0.08), 0.04), wood, self.tint() * 0.5)
        return o.finish()

    def sofa(self, o: ObjectBuilder, w, d, seat_h, back_h):
        fab, tint = self.mat("fabric"), self.tint()
        arm = 0.18
        o.box((w, d, 0.12), (0, d / 2, 0.08), self.mat("wood"), tint * 0.5)  # plinth
        o.box((w - 2 * arm, d - 0.2, seat_h - 0.14), (0, 0.2 + (d - 0.2) / 2, 0.14 + (seat_h - 0.14) / 2), fab, tint)
        o.box((w, 0.2, back_h - 0.14), (0, 0.1, 0.14 + (back_h - 0.14) / 2), fab, tint * 0.9)
        for s in (-1, 1):
            o.box((arm, d, 0.62 - 0.14), (s * (w - arm) / 2, d / 2, 0.14 + 0.24), fab, tint * 0.95)
        return o.finish()

    def table(self, o: ObjectBuilder, w, d, h):
        wood, tint = self.mat("wood"), self.tint()
        o.box((w, d, 0.04), (0, 0, h - 0.02), wood, tint)
        for k in range(4):
            o.box((0.05, 0.05, h - 0.04), (((k % 2) - 0.5) * (w - 0.1), ((k // 2) - 0.5) * (d - 0.1), (h - 0.04) / 2), wood, tint * 0.8)
        return o.finish()

    def chair(self, o: ObjectBuilder, office: bool):
        tint = self.tint(0.35)
        if office:
            fab, metal = self.mat("fabric"), self.mat("plain")
            V, F = _cylinder(0.3, 0.3, 0.05, 0.0, 5)
            o.mesh(V, F, metal, tint * 0.4)
            V, F = _cylinder(0.025, 0.025, 0.4, 0.05, 8)
            o.mesh(V, F, metal, tint * 0.5)
            o.box((0.48, 0.46, 0.08), (0, 0, 0.49), fab, tint)
            o.box((0.44, 0.06, 0.5), (0, -0.22, 0.8), fab, tint)
        else:
            wood = self.mat("wood")
            o.box((0.44, 0.42, 0.04), (0, 0, 0.45), wood, tint)
            for k in range(4):
                o.box((0.035, 0.035, 0.43), (((k % 2) - 0.5) * 0.38, ((k // 2) - 0.5) * 0.36, 0.215), wood, tint * 0.8)
            o.box((0.44, 0.035, 0.45), (0, -0.195, 0.47 + 0.225), wood, tint * 0.9)
            o.box((0.36, 0.02, 0.22), (0, -0.2, 0.78), self.mat("fabric"), self.tint())
        return o.finish()

    def dresser(self, o: ObjectBuilder, w, d, h):
        wood, tint = self.mat("wood"), self.tint()
        knob = self.mat("plain")
        o.box((w, d, h - 0.08), (0, d / 2, 0.08 + (h - 0.08) / 2), wood, tint)
        o.box((w - 0.04, d - 0.04, 0.08), (0, d / 2, 0.04), wood, tint * 0.5)
        rows = 3 if h > 0.6 else 2
        cols = 2 if w > 1.0 else 1
        dh = (h - 0.14) / rows
        dw = (w - 0.06) / cols
        for r in range(rows):
            for c in range(cols):
                cx = -w / 2 + 0.03 + dw * (c + 0.5)
                cz = 0.1 + dh * (r + 0.5)
                o.box((dw - 0.03, 0.015, dh - 0.03), (cx, d + 0.007, cz), wood, tint * 0.85)
                o.box((0.08, 0.025, 0.02), (cx, d + 0.02, cz + dh * 0.2), knob, np.float32([0.25, 0.25, 0.22]))
        return o.finish()

    def tv(self, o: ObjectBuilder, base_z, w, h):
        plastic = self.mat("plain")
        o.box((0.25, 0.18, 0.02), (0, 0.1, base_z + 0.01), plastic, np.float32([0.15, 0.15, 0.15]))
        o.box((0.05, 0.04, 0.08), (0, 0.08, base_z + 0.06), plastic, np.float32([0.15, 0.15, 0.15]))
        o.box((w, 0.05, h), (0, 0.08, base_z + 0.1 + h / 2), plastic, np.float32([0.12, 0.12, 0.12]), skip=("+y",))
        V, F = _quad([-w / 2 + 0.01, 0.106, base_z + 0.11], [w - 0.02, 0, 0], [0, 0, h - 0.02])
        o._emit(V, F, self.mat("screen"), np.float32([1, 1, 1]), np.array([1.0, 0, 0]) * (w - 0.02), np.array([0, 0, 1.0]) * (h - 0.02), fit_origin=V[0])
        return o.finish()

    def monitor(self, o: ObjectBuilder, base_z, w, h):
        return self.tv(o, base_z, w, h)

    def desk(self, o: ObjectBuilder, w, d, h):
        wood, tint = self.mat("wood"), self.tint()
        o.box((w, d, 0.03), (0, d / 2, h - 0.015), wood, tint)
        for s in (-1, 1):
            o.box((0.03, d - 0.04, h - 0.03), (s * (w / 2 - 0.03), d / 2, (h - 0.03) / 2), wood, tint * 0.85)
        o.box((w - 0.1, 0.02, 0.35), (0, 0.03, h - 0.2), wood, tint * 0.7)  # modesty panel
        return o.finish()

    def bookshelf(self, o: ObjectBuilder, w, d, h):
        wood, tint = self.mat("wood"), self.tint()
        books = self.mat("books")
        shelves = int(round(h / 0.38))
        o.box((w, 0.02, h), (0, 0.01, h / 2), wood, tint * 0.8)  # back
        for s in (-1, 1):
            o.box((0.025, d, h), (s * (w / 2 - 0.0125), d / 2, h / 2), wood, tint)
        sh = (h - 0.05) / shelves
        for k in range(shelves + 1):
            o.box((w - 0.05, d - 0.02, 0.025), (0, d / 2, 0.05 + k * sh), wood, tint)
        for k in range(shelves):  # rows of books standing on each shelf
            x = -w / 2 + 0.03
            z0 = 0.05 + k * sh + 0.0125
            while x < w / 2 - 0.06:
                bw = self.u(0.02, 0.05)
                bh = self.u(0.6, 0.9) * sh
                if self.rng.random() < 0.12:
                    x += bw * 2
                    continue
                bd = self.u(0.6, 0.9) * d
                bx = min(x + bw / 2, w / 2 - 0.03 - bw / 2)
                o.box((bw, bd, bh), (bx, 0.02 + bd / 2, z0 + bh / 2), books, self.tint(0.5))
                x += bw + 0.002
        return o.finish()

    def garbage_bin(self, o: ObjectBuilder, r, h):
        plastic = self.mat("plain")
        tint = self.tint(0.5) * 0.7
        V, F = _cylinder(r * 0.85, r, h, 0.0, 14, cap_top=False)
        o.mesh(V, F, plastic, tint)
        V, F = _cylinder(r * 1.04, r * 1.04, 0.02, h - 0.02, 14, cap_top=True, cap_bottom=False)
        o.mesh(V, F, plastic, tint * 0.7)
        return o.finish()

    def box_obj(self, o: ObjectBuilder, s, z0=0.0, yaw=0.0):
        o.box(s, (0, 0, z0 + s[2] / 2), self.mat("cardboard"), self.tint(0.1), sub_R=rot_z(yaw))
        return o.finish()

    def door(self, o: ObjectBuilder, w, h):
        wood, tint = self.mat("wood"), self.tint()
        frame_t = self.tint(0.1) * 0.9
        o.box((w, 0.04, h), (0, 0.03, h / 2), wood, tint)
        for s in (-1, 1):
            o.box((0.07, 0.025, h + 0.07), (s * (w / 2 + 0.035), 0.0125, (h + 0.07) / 2), self.mat("plain"), frame_t)
        o.box((w + 0.14, 0.025, 0.07), (0, 0.0125, h + 0.035), self.mat("plain"), frame_t)
        for k in range(2):  # recessed panels
            o.box((w * 0.65, 0.01, h * 0.3), (0, 0.055, h * (0.3 + 0.42 * k)), wood, tint * 0.85)
        o.box((0.12, 0.05, 0.03), (w * 0.38, 0.075, 1.0), self.mat("plain"), np.float32([0.7, 0.65, 0.4]))
        return o.finish()

    # --- groups (placed against a wall) ------------------------------------------------------

    def group(self, name: str):
        """Returns (width, depth, height, build(R_group, t_group)) for a named group."""
        u = self.u
        if name == "bed":
            bw, bl, bh = u(1.4, 1.8), u(1.95, 2.1), u(0.5, 0.6)
            nw, nd, nh = u(0.4, 0.5), u(0.35, 0.42), u(0.5, 0.6)
            two = self.rng.random() < 0.7
            W = nw + 0.05 + bw + (0.05 + nw if two else 0.0)

            def build(R, t):
                self.night_stand(self.obj("night stand", R, t, nw / 2, nd / 2 + 0.02), nw, nd, nh)
                self.lamp(self.obj("lamp", R, t, nw / 2, nd / 2 + 0.02), nh, tall=False)
                bx = nw + 0.05 + bw / 2
                self.bed(self.obj("bed", R, t, bx, 0.0), bw, bl, bh)
                n_p = 2 if bw > 1.2 else 1
                for k in range(n_p):
                    px = bx + (k - (n_p - 1) / 2) * bw / 2
                    self.pillow(self.obj("pillow", R, t, px, 0.3, yaw=u(-0.15, 0.15), z=bh), u(0.55, 0.7), u(0.35, 0.45), u(0.12, 0.18))
                if two:
                    x2 = nw + 0.1 + bw + nw / 2
                    self.night_stand(self.obj("night stand", R, t, x2, nd / 2 + 0.02), nw, nd, nh)
                    if self.rng.random() < 0.5:
                        self.lamp(self.obj("lamp", R, t, x2, nd / 2 + 0.02), nh, tall=False)

            return W, bl, 1.0, build
        if name == "sofa":
            sw, sd = u(1.7, 2.3), u(0.85, 0.95)
            lamp = self.rng.random() < 0.6
            W = sw + (0.5 if lamp else 0.0)

            def build(R, t):
                self.sofa(self.obj("sofa", R, t, sw / 2, 0.0), sw, sd, 0.45, u(0.8, 0.9))
                n_p = int(self.rng.integers(2, 4))
                for k in range(n_p):
                    px = sw / 2 + (k - (n_p - 1) / 2) * (sw - 0.5) / max(n_p, 2)
                    self.pillow(self.obj("pillow", R, t, px, 0.32, yaw=u(-0.2, 0.2), z=0.45), u(0.4, 0.5), u(0.15, 0.2), u(0.35, 0.45))
                if lamp:
                    self.lamp(self.obj("lamp", R, t, sw + 0.3, 0.3), 0.0, tall=True)

            return W, sd, 0.9, build
        if name == "tv":
            dw, dd, dh = u(1.2, 1.6), u(0.4, 0.5), u(0.5, 0.75)
            tw = min(dw - 0.1, u(0.9, 1.3))

            def build(R, t):
                self.dresser(self.obj("dresser", R, t, dw / 2, 0.0), dw, dd, dh)
                self.tv(self.obj("tv", R, t, dw / 2, 0.05, z=dh), 0.0, tw, tw * 0.58)

            return dw, dd, dh + tw * 0.6, build
        if name == "dresser":
            dw, dd, dh = u(0.9, 1.4), u(0.45, 0.55), u(0.8, 1.1)

            def build(R, t):
                self.dresser(self.obj("dresser", R, t, dw / 2, 0.0), dw, dd, dh)
                if self.rng.random() < 0.5:
                    self.box_obj(self.obj("box", R, t, dw * 0.3, dd * 0.5, z=dh), (0.3, 0.25, 0.2), yaw=u(-0.3, 0.3))

            return dw, dd, dh, build
        if name == "desk":
            dw, dd, dh = u(1.2, 1.6), u(0.6, 0.75), u(0.72, 0.76)
            mw = u(0.5, 0.65)

            def build(R, t):
                self.desk(self.obj("desk", R, t, dw / 2, 0.0), dw, dd, dh)
                self.monitor(self.obj("monitor", R, t, dw / 2, 0.12, yaw=u(-0.1, 0.1), z=dh), 0.0, mw, mw * 0.6)
                if self.rng.random() < 0.6:
                    self.lamp(self.obj("lamp", R, t, dw - 0.15, 0.2, z=dh), 0.0, tall=False)
                self.chair(self.obj("chair", R, t, dw / 2 + u(-0.1, 0.1), dd + 0.2, yaw=np.pi + u(-0.3, 0.3)), office=True)

            return dw, dd + 0.55, 1.3, build
        if name == "dining":
            tw, td = u(1.2, 1.5), u(0.8, 0.9)
            W = tw + 0.3

            def build(R, t):
                cx, cy = W / 2, 0.55 + td / 2
                self.table(self.obj("table", R, t, cx, cy, yaw=u(-0.03, 0.03)), tw, td, 0.75)
                for side in (-1, 1):
                    for k in (-1, 1):
                        yaw = (np.pi if side > 0 else 0.0) + u(-0.25, 0.25)
                        y = cy + side * (td / 2 + 0.15) + u(-0.05, 0.1) * side
                        self.chair(self.obj("chair", R, t, cx + k * tw / 4, y, yaw=yaw), office=False)

            return W, td + 1.1, 1.0, build
        if name == "bookshelf":
            bw, bd, bh = u(0.8, 1.2), u(0.3, 0.36), u(1.6, 2.0)
            return bw, bd, bh, lambda R, t: self.bookshelf(self.obj("bookshelf", R, t, bw / 2, 0.0), bw, bd, bh)
        if name == "bin":
            r, h = u(0.13, 0.18), u(0.3, 0.45)
            return 2 * r + 0.05, 2 * r + 0.05, h, lambda R, t: self.garbage_bin(self.obj("garbage bin", R, t, r + 0.025, r + 0.025), r, h)
        if name == "boxes":
            s1 = (u(0.35, 0.55), u(0.3, 0.45), u(0.25, 0.4))
            stack = self.rng.random() < 0.6
            s2 = (u(0.25, 0.35), u(0.25, 0.3), u(0.2, 0.3))

            def build(R, t):
                self.box_obj(self.obj("box", R, t, 0.3, 0.3), s1, yaw=u(-0.2, 0.2))
                if stack:
                    self.box_obj(self.obj("box", R, t, 0.3, 0.3), s2, z0=s1[2], yaw=u(-0.4, 0.4))

            return 0.62, 0.62, s1[2] + (s2[2] if stack else 0), build
        if name == "door":
            dw, dh = u(0.8, 0.9), u(2.0, 2.05)
            return dw + 0.2, 0.5, dh + 0.1, lambda R, t: self.door(self.obj("door", R, t, dw / 2 + 0.1, 0.0), dw, dh)
        raise KeyError(name)


ROOM_TEMPLATES = {
    "bedroom": ["bed", "dresser", "bookshelf", "bin", "door", "boxes", "desk"],
    "living": ["sofa", "tv", "dining", "bookshelf", "bin", "door", "boxes"],
    "office": ["desk", "bookshelf", "boxes", "bin", "door", "desk", "bookshelf", "sofa"],
}


# ---------------------------------------------------------------- the house


class HouseBuilder:
    def __init__(self, rng: np.random.Generator, texture_size: int) -> None:
        self.rng = rng
        self.atlas = TextureAtlas(rng, texture_size)
        self.mesh = MeshBuilder()
        self.objects: list[ObjectInfo] = []
        self._inst = 0
        self.room_index = 0

    def next_instance(self) -> int:
        self._inst += 1
        return self._inst

    def structure(self, V, F, mat, tint, face_u, face_v, cls: str, offset=None):
        """Walls, floor, ceiling (instance 0); `offset` (2,) texels, else a random texture offset."""
        tpm = self.atlas.size / self.atlas.materials[mat].repeat_m
        off = self.rng.uniform(0, self.atlas.size, 2) if offset is None else np.asarray(offset, float)
        u, v = _planar_axes(V, F, tpm, off, face_u, face_v)
        self.mesh.add(V, F, mat, tint, u, v, 0, CLASS_ID[cls])

    def wall_quad(self, p0, pu, pv, mat, tint, offset=None):
        V, F = _quad(p0, pu, pv)
        self.structure(V, F, mat, tint, np.asarray(pu, float), np.asarray(pv, float), "wall", offset)


def _rect_overlap(a, b) -> bool:
    return a[0] < b[2] and b[0] < a[2] and a[1] < b[3] and b[1] < a[3]


def build_house(rng: np.random.Generator, cfg) -> House:
    """A random house for `cfg` (a SynthConfig): rooms, corridors, furniture, pictures.

    With `cfg.identical_rooms` every room is a copy of the first (same size, kind, floor, walls,
    furniture and posters at the same room-relative places, textures included); only the door
    openings differ, and posters keep clear of every wall that has an opening in any room."""
    hb = HouseBuilder(rng, cfg.texture_size_px)
    atlas = hb.atlas
    n_rooms = cfg.rooms
    identical = bool(cfg.identical_rooms) and n_rooms > 1
    kinds = list(ROOM_TEMPLATES)
    start = int(rng.integers(0, len(kinds)))
    rooms: list[Room] = []
    x = 0.0
    corridors = []
    for i in range(n_rooms):
        W = float(rng.uniform(cfg.room_width_min_m, cfg.room_width_max_m))
        D = float(rng.uniform(cfg.room_depth_min_m, cfg.room_depth_max_m))
        kind = kinds[(start + i) % len(kinds)]
        if identical and i > 0:
            W, D, kind = rooms[0].width_m, rooms[0].depth_m, rooms[0].kind
        room = Room(i, kind, x, W, D, cfg.room_height_m)
        if i > 0:
            room.openings.append("west")
        if i < n_rooms - 1:
            room.openings.append("east")
        rooms.append(room)
        x += W
        if i < n_rooms - 1:
            corridors.append((x, x + cfg.corridor_length_m))
            x += cfg.corridor_length_m
    furn = Furnisher(hb)
    cw = cfg.corridor_width_m
    wall_mats = [atlas.add(k) for k in ("wallpaper", "wallpaper", "bricks", "wallpaper")]
    bare_mat = atlas.add("plain", contrast=0.03) if cfg.bare_wall_s > 0 else None
    floor_mats = [atlas.add("tiles"), atlas.add("parquet"), atlas.add("parquet")]
    ceil_mat = atlas.add("plain", contrast=0.04)
    poster_mats = [atlas.add("poster") for _ in range(6)]
    grey = np.ones(3, np.float32)
    all_openings = sorted({side for r in rooms for side in r.openings})
    template: _RoomTemplate | None = None
    for room in rooms:
        hb.room_index = room.index
        if template is not None:
            _replicate_room(hb, template, room, cw)
            continue
        first_block, first_object = len(hb.mesh.V), len(hb.objects)
        x0, W, D, H = room.x0_m, room.width_m, room.depth_m, room.height_m
        y0, y1, x1 = -D / 2, D / 2, x0 + W
        fm = floor_mats[int(rng.integers(0, len(floor_mats)))]
        V, F = _quad([x0, y0, 0], [W, 0, 0], [0, D, 0])
        hb.structure(V, F, fm, grey, np.array([1.0, 0, 0]), np.array([0, 1.0, 0]), "floor")
        V, F = _quad([x0, y0, H], [W, 0, 0], [0, D, 0])
        hb.structure(V, F, ceil_mat, grey, np.array([1.0, 0, 0]), np.array([0, 1.0, 0]), "ceiling")
        wm = wall_mats[int(rng.integers(0, len(wall_mats)))]
        wt = furn.tint(0.15)
        hb.wall_quad([x0, y0, 0], [W, 0, 0], [0, 0, H], wm, wt)  # south
        hb.wall_quad([x1, y1, 0], [-W, 0, 0], [0, 0, H], wm, wt)  # north
        side_blocks = range(len(hb.mesh.V), len(hb.mesh.V))
        if identical:  # one texture offset per wall, kept by every room whatever its openings
            side_offsets = {side: rng.uniform(0, atlas.size, 2) for side in ("west", "east")}
            _side_walls(hb, room, wm, wt, cw, side_offsets, bare_mat)
            side_blocks = range(side_blocks.start, len(hb.mesh.V))
        for side, xw, sgn in () if identical else (("west", x0, 1), ("east", x1, -1)):
            if side in room.openings:
                # two segments either side of a full-height opening as wide as the corridor
                hb.wall_quad([xw, y0, 0], [0, D / 2 - cw / 2, 0], [0, 0, H], wm, wt)
                hb.wall_quad([xw, cw / 2, 0], [0, D / 2 - cw / 2, 0], [0, 0, H], wm, wt)
            elif side == "west" and room.index == 0 and bare_mat is not None:
                hb.wall_quad([xw, y0, 0], [0, D, 0], [0, 0, H], bare_mat, wt)  # the bare wall
            else:
                hb.wall_quad([xw, y0, 0], [0, D, 0], [0, 0, H], wm, wt)
        _furnish(hb, furn, room, cfg)
        _pictures(hb, room, poster_mats, cfg, all_openings if identical else None)
        if identical:
            blocks = [j for j in range(first_block, len(hb.mesh.V)) if j not in side_blocks]
            template = _RoomTemplate(room, blocks, hb.objects[first_object:], wm, wt, side_offsets)
    corr_wall = atlas.add("bricks")
    for xa, xb in corridors:
        L = xb - xa
        V, F = _quad([xa, -cw / 2, 0], [L, 0, 0], [0, cw, 0])
        hb.structure(V, F, floor_mats[0], grey, np.array([1.0, 0, 0]), np.array([0, 1.0, 0]), "floor")
        V, F = _quad([xa, -cw / 2, cfg.room_height_m], [L, 0, 0], [0, cw, 0])
        hb.structure(V, F, ceil_mat, grey, np.array([1.0, 0, 0]), np.array([0, 1.0, 0]), "ceiling")
        hb.wall_quad([xa, -cw / 2, 0], [L, 0, 0], [0, 0, cfg.room_height_m], corr_wall, grey)
        hb.wall_quad([xb, cw / 2, 0], [-L, 0, 0], [0, 0, cfg.room_height_m], corr_wall, grey)
        # a few posters along the corridor
        for k, xp in enumerate(np.arange(xa + 0.4, xb - 0.6, 1.0)):
            m = poster_mats[int(rng.integers(0, len(poster_mats)))]
            side = 1 if k % 2 else -1
            _poster(hb, m, np.array([xp, side * (cw / 2 - 0.005), 1.5]), 0.0 if side < 0 else np.pi, 0.5, 0.65, -1)

    mb = hb.mesh
    mesh = SceneMesh(
        vertices_m=np.concatenate(mb.V),
        triangles=np.concatenate(mb.F),
        material=np.concatenate(mb.attrs["mat"]),
        tint=np.concatenate(mb.attrs["tint"]),
        u_axes=np.concatenate(mb.attrs["u"]),
        v_axes=np.concatenate(mb.attrs["v"]),
        instance=np.concatenate(mb.attrs["inst"]),
        class_id=np.concatenate(mb.attrs["cls"]),
    )
    _centroids(mesh, hb.objects)
    return House(
        rooms=rooms,
        corridors=corridors,
        corridor_width_m=cw,
        objects=hb.objects,
        mesh=mesh,
        atlas=atlas.array(),
        material_repeat_m=np.array([m.repeat_m for m in atlas.materials]),
        material_names=[m.name for m in atlas.materials],
    )


@dataclass
class _RoomTemplate:
    """The first room of a house of identical rooms: what the other rooms copy."""

    room: Room
    blocks: list[int]  # its mesh blocks except the west and east walls (openings differ)
    objects: list[ObjectInfo]
    wall_mat: int
    wall_tint: np.ndarray
    side_offsets: dict  # "west"/"east" -> texture offset (2,) texels


def _side_walls(hb: HouseBuilder, room: Room, mat: int, tint, cw: float, offsets: dict, bare_mat: int | None) -> None:
    """The west and east walls of a room of a house of identical rooms, with its openings."""
    x0, W, D, H = room.x0_m, room.width_m, room.depth_m, room.height_m
    y0 = -D / 2
    for side, xw in (("west", x0), ("east", x0 + W)):
        off = offsets[side]
        if side in room.openings:
            hb.wall_quad([xw, y0, 0], [0, D / 2 - cw / 2, 0], [0, 0, H], mat, tint, off)
            hb.wall_quad([xw, cw / 2, 0], [0, D / 2 - cw / 2, 0], [0, 0, H], mat, tint, off)
        elif side == "west" and room.index == 0 and bare_mat is not None:
            hb.wall_quad([xw, y0, 0], [0, D, 0], [0, 0, H], bare_mat, tint, off)  # the bare wall
        else:
            hb.wall_quad([xw, y0, 0], [0, D, 0], [0, 0, H], mat, tint, off)


def _replicate_room(hb: HouseBuilder, t: _RoomTemplate, room: Room, cw: float) -> None:
    """Room `room` as a copy of the template room moved along x: floor, ceiling, south and north
    walls, furniture and posters (new instance ids, same room-relative places and textures); its
    own west and east walls with its own openings."""
    shift = np.array([room.x0_m - t.room.x0_m, 0.0, 0.0])
    new_inst = {0: 0}
    for o in t.objects:
        new_inst[o.instance_id] = hb.next_instance()
        hb.objects.append(
            ObjectInfo(new_inst[o.instance_id], o.class_name, room.index, o.box_centre_m + shift, o.box_size_m.copy(), o.box_rotation.copy())
        )
    for j in t.blocks:
        hb.mesh.copy_block(j, shift, new_inst[int(hb.mesh.attrs["inst"][j][0])])
    _side_walls(hb, room, t.wall_mat, t.wall_tint, cw, t.side_offsets, None)
    room.wall_items = {k: list(v) for k, v in t.room.wall_items.items()}


def walk_zone(room: Room, cfg) -> list[tuple[float, float, float, float]]:
    """Rectangles (xmin, ymin, xmax, ymax) kept free of furniture for the camera path."""
    cx = room.centre_xy[0]
    r, m = cfg.path_lobe_radius_m, cfg.path_clearance_m
    zones = [(cx - 2 * r - m, -r - m, cx + 2 * r + m, r + m)]
    if room.openings:
        s = cfg.corridor_width_m / 2 + 0.15
        zones.append((room.x0_m - 0.1, -s, room.x0_m + room.width_m + 0.1, s))
    return zones


def _furnish(hb: HouseBuilder, furn: Furnisher, room: Room, cfg) -> None:
    rng = hb.rng
    x0, W, D = room.x0_m, room.width_m, room.depth_m
    x1, y0, y1 = x0 + W, -D / 2, D / 2
    # walls: (start point, direction along the wall, inward normal, length)
    walls = {
        "south": (np.array([x0, y0]), np.array([1.0, 0]), np.array([0, 1.0]), W),
        "north": (np.array([x1, y1]), np.array([-1.0, 0]), np.array([0, -1.0]), W),
        "west": (np.array([x0, y1]), np.array([0, -1.0]), np.array([1.0, 0]), D),
        "east": (np.array([x1, y0]), np.array([0, 1.0]), np.array([-1.0, 0]), D),
    }
    if room.index == 0 and cfg.bare_wall_s > 0:
        del walls["west"]  # kept bare for the featureless stretch of the camera path
    taken = list(walk_zone(room, cfg))
    room.wall_items = {k: [] for k in ("south", "north", "west", "east")}  # (start, end, height) along walls
    groups = list(ROOM_TEMPLATES[room.kind])
    first, rest = groups[:1], groups[1:]
    rng.shuffle(rest)
    for name in first + rest:
        gw, gd, gh, build = furn.group(name)
        names = list(walls)
        rng.shuffle(names)
        placed = False
        for wname in names:
            p0, dvec, nvec, L = walls[wname]
            cursor = 0.08 + float(rng.uniform(0, 0.6))
            while cursor + gw < L - 0.08 and not placed:
                a = p0 + dvec * cursor
                b = a + dvec * gw + nvec * gd
                rect = (min(a[0], b[0]), min(a[1], b[1]), max(a[0], b[0]), max(a[1], b[1]))
                grown = (rect[0] - 0.05, rect[1] - 0.05, rect[2] + 0.05, rect[3] + 0.05)
                if not any(_rect_overlap(grown, t) for t in taken):
                    yaw = np.arctan2(dvec[1], dvec[0])
                    R = rot_z(yaw)
                    t = np.array([a[0], a[1], 0.0])
                    build(R, t)
                    taken.append(rect)
                    room.wall_items[wname].append((cursor, cursor + gw, gh))
                    placed = True
                cursor += 0.15
            if placed:
                break


def _poster(hb: HouseBuilder, mat: int, centre: np.ndarray, yaw: float, w: float, h: float, room: int) -> None:
    R = rot_z(yaw)
    o = ObjectBuilder(hb, "picture", R, centre, room)
    V, F = _quad([-w / 2, 0.012, -h / 2], [w, 0, 0], [0, 0, h])
    o.box((w + 0.03, 0.01, h + 0.03), (0, 0.005, 0), mat, np.float32([0.15, 0.15, 0.15]), skip=("+y",))
    o._emit(V, F, mat, np.ones(3, np.float32), np.array([w, 0, 0]), np.array([0, 0, h]), fit_origin=V[0])
    o.finish()


def _pictures(hb: HouseBuilder, room: Room, poster_mats: list[int], cfg, openings: list[str] | None = None) -> None:
    """Posters and pictures on the walls, above low furniture, never over tall furniture or doors
    (nor over the openings of `openings`, by default the room's own)."""
    rng = hb.rng
    openings = room.openings if openings is None else openings
    x0, W, D = room.x0_m, room.width_m, room.depth_m
    walls = {
        "south": (np.array([x0, -D / 2]), np.array([1.0, 0]), W),
        "north": (np.array([x0 + W, D / 2]), np.array([-1.0, 0]), W),
        "west": (np.array([x0, D / 2]), np.array([0, -1.0]), D),
        "east": (np.array([x0 + W, -D / 2]), np.array([0, 1.0]), D),
    }
    if room.index == 0 and cfg.bare_wall_s > 0:
        del walls["west"]
    for wname, (p0, dvec, L) in walls.items():
        pos = float(rng.uniform(0.3, 0.8))
        while pos < L - 0.6:
            w, h = float(rng.uniform(0.4, 0.9)), float(rng.uniform(0.4, 0.8))
            a, b = pos, pos + w
            blocked = any(s - 0.05 < b and a < e + 0.05 and gh > 1.15 for s, e, gh in room.wall_items[wname])
            opening = wname in openings and abs((p0 + dvec * (a + b) / 2)[1]) < cfg.corridor_width_m / 2 + w / 2 + 0.1
            if not blocked and not opening and b < L - 0.2 and rng.random() < 0.8:
                c = p0 + dvec * (a + w / 2)
                yaw = np.arctan2(dvec[1], dvec[0])
                _poster(hb, poster_mats[int(rng.integers(0, len(poster_mats)))], np.array([c[0], c[1], float(rng.uniform(1.4, 1.7))]), yaw, w, h, room.index)
                pos = b + float(rng.uniform(0.3, 0.9))
            else:
                pos += 0.25


def _centroids(mesh: SceneMesh, objects: list[ObjectInfo]) -> None:
    """Area-weighted surface centroid of each object's triangles."""
    V, F = mesh.vertices_m, mesh.triangles
    a, b, c = V[F[:, 0]], V[F[:, 1]], V[F[:, 2]]
    area = 0.5 * np.linalg.norm(np.cross(b - a, c - a), axis=1)
    cent = (a + b + c) / 3
    n = int(mesh.instance.max()) + 1
    w = np.bincount(mesh.instance, weights=area, minlength=n)
    sums = np.stack([np.bincount(mesh.instance, weights=area * cent[:, k], minlength=n) for k in range(3)], 1)
    for o in objects:
        o.centroid_m = sums[o.instance_id] / max(w[o.instance_id], 1e-12)
