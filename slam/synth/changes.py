"""Objects moved or removed between sessions of one house (`synth.moved`, `synth.removed`).

Only objects of MOVABLE_CLASSES with nothing resting on them can change (a box under another
box, a night stand under a lamp stay put). Rooms the session's camera enters come first, so the
changes are seen. A moved object turns about z by a random angle and stands on a free floor spot
of its own room: inside the room 5 cm from the walls, clear (by 5 cm) of every other object's
footprint and of the walk zone kept for the camera path, at least 0.5 m from where it was. Its
triangles (and their texture mapping) move with it; a removed object's triangles are deleted.
Everything is drawn from the generator given (rng (seed, 4, session)), so the same seed and
session give the same changes. Instance ids of all other objects stay as they were.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from slam.errors import InputError
from slam.synth.layout import House, ObjectInfo, Room, rot_z, walk_zone

MOVABLE_CLASSES = ("chair", "box", "garbage bin", "lamp", "pillow")
_MARGIN_M = 0.05  # clearance of a moved object from walls and other footprints, m
_MIN_SHIFT_M = 0.5  # a moved object's centre moves at least this far, m
_TRIES = 4000  # random floor spots tried per moved object


@dataclass(frozen=True)
class ObjectChange:
    """One object changed in a session: `new_centre_m` None when it was removed (world, metres)."""

    instance_id: int
    class_name: str
    room: int
    action: str  # "moved" or "removed"
    old_centre_m: np.ndarray  # (3,) box centre in session 1
    new_centre_m: np.ndarray | None  # (3,) box centre in this session
    turn_rad: float  # rotation about z applied to a moved object, rad

    def as_json(self) -> dict:
        r5 = lambda v: None if v is None else [round(float(x), 5) for x in v]  # noqa: E731
        return {"instance_id": self.instance_id, "class": self.class_name, "room": self.room, "action": self.action,
                "old_centre_m": r5(self.old_centre_m), "new_centre_m": r5(self.new_centre_m),
                "turn_rad": round(self.turn_rad, 6)}  # fmt: skip


def _footprint(o: ObjectInfo, centre: np.ndarray | None = None, R: np.ndarray | None = None) -> tuple[float, float, float, float]:
    """Axis-aligned xy rectangle (xmin, ymin, xmax, ymax) of an object's oriented box, m."""
    c = o.box_centre_m if centre is None else centre
    R = o.box_rotation if R is None else R
    h = o.box_size_m / 2
    corners = np.array([[sx * h[0], sy * h[1], 0.0] for sx in (-1, 1) for sy in (-1, 1)]) @ R.T + c
    return (corners[:, 0].min(), corners[:, 1].min(), corners[:, 0].max(), corners[:, 1].max())


def _overlap(a, b, margin: float = 0.0) -> bool:
    return a[0] - margin < b[2] and b[0] - margin < a[2] and a[1] - margin < b[3] and b[1] - margin < a[3]


def _carries_something(o: ObjectInfo, objects: list[ObjectInfo]) -> bool:
    """Whether another object rests on o: its bottom at or above o's top, footprints overlapping."""
    top = o.box_centre_m[2] + o.box_size_m[2] / 2
    fo = _footprint(o)
    for p in objects:
        if p is o or p.class_name == "picture":
            continue
        if p.box_centre_m[2] - p.box_size_m[2] / 2 >= top - 0.03 and _overlap(fo, _footprint(p)):
            return True
    return False


def movable_objects(house: House) -> list[ObjectInfo]:
    """Objects that may move or go: movable class, nothing resting on them."""
    return [o for o in house.objects if o.class_name in MOVABLE_CLASSES and not _carries_something(o, house.objects)]


def rooms_visited(house: House, T_world_cam: np.ndarray) -> set[int]:
    """Indices of the rooms whose floor holds at least one camera centre."""
    c = T_world_cam[:, :3, 3]
    return {r.index for r in house.rooms if np.any((c[:, 0] >= r.x0_m) & (c[:, 0] <= r.x0_m + r.width_m) & (np.abs(c[:, 1]) <= r.depth_m / 2))}


def _free_spot(o: ObjectInfo, room: Room, taken: list, cfg, rng: np.random.Generator):
    """(centre (3,), R (3,3), turn rad) of o on a free floor spot of `room`, or None."""
    x0, x1, y0, y1 = room.x0_m, room.x0_m + room.width_m, -room.depth_m / 2, room.depth_m / 2
    zones = walk_zone(room, cfg)
    for _ in range(_TRIES):
        turn = float(rng.uniform(-np.pi, np.pi))
        R = rot_z(turn) @ o.box_rotation
        c = np.array([rng.uniform(x0, x1), rng.uniform(y0, y1), o.box_size_m[2] / 2])
        fp = _footprint(o, c, R)
        if fp[0] < x0 + _MARGIN_M or fp[2] > x1 - _MARGIN_M or fp[1] < y0 + _MARGIN_M or fp[3] > y1 - _MARGIN_M:
            continue
        if np.linalg.norm(c[:2] - o.box_centre_m[:2]) < _MIN_SHIFT_M:
            continue
        if any(_overlap(fp, z) for z in zones) or any(_overlap(fp, t, _MARGIN_M) for t in taken):
            continue
        return c, R, turn
    return None


def _move_mesh(house: House, inst: int, c_old: np.ndarray, c_new: np.ndarray, Rz: np.ndarray) -> None:
    """Move instance `inst`'s triangles by p' = Rz (p - c_old) + c_new, texture mapping with them."""
    m = house.mesh
    tri = m.instance == inst
    vid = np.unique(m.triangles[tri])
    m.vertices_m[vid] = (m.vertices_m[vid] - c_old) @ Rz.T + c_new
    for ax in (m.u_axes, m.v_axes):  # u = a.p + o = a'.p' + o' with a' = Rz a, o' = o + a.c_old - a'.c_new
        a = ax[tri, :3]
        a_new = a @ Rz.T
        ax[tri, 3] += a @ c_old - a_new @ c_new
        ax[tri, :3] = a_new


def _remove_mesh(house: House, inst: int) -> None:
    """Delete instance `inst`'s triangles and the vertices only they used."""
    m = house.mesh
    keep = m.instance != inst
    used = np.unique(m.triangles[keep])
    remap = np.full(len(m.vertices_m), -1, np.int64)
    remap[used] = np.arange(len(used))
    m.vertices_m = m.vertices_m[used]
    m.triangles = remap[m.triangles[keep]]
    for name in ("material", "tint", "u_axes", "v_axes", "instance", "class_id"):
        setattr(m, name, getattr(m, name)[keep])


def change_objects(house: House, cfg, rng: np.random.Generator, T_world_cam: np.ndarray) -> list[ObjectChange]:
    """Move cfg.moved and remove cfg.removed movable objects of `house` (edited in place; its
    `changes` list set); objects in rooms the path T_world_cam enters are chosen first."""
    n_move, n_remove = cfg.moved, cfg.removed
    if n_move + n_remove == 0:
        return []
    cand = movable_objects(house)
    if n_move + n_remove > len(cand):
        raise InputError("synth.moved", f"{n_move} moved + {n_remove} removed objects asked for, but the house of seed {cfg.seed} has only {len(cand)} movable ones")
    seen = rooms_visited(house, T_world_cam)
    first = [cand[i] for i in rng.permutation(len(cand)) if cand[i].room in seen]
    rest = [cand[i] for i in rng.permutation(len(cand)) if cand[i].room not in seen]
    chosen = (first + rest)[: n_move + n_remove]
    changed = {o.instance_id for o in chosen}
    taken = [_footprint(o) for o in house.objects if o.instance_id not in changed and o.box_centre_m[2] - o.box_size_m[2] / 2 < 1.2]
    changes = []
    for k, o in enumerate(chosen):
        c_old = o.box_centre_m.copy()
        if k >= n_move:
            _remove_mesh(house, o.instance_id)
            house.objects = [p for p in house.objects if p.instance_id != o.instance_id]
            changes.append(ObjectChange(o.instance_id, o.class_name, o.room, "removed", c_old, None, 0.0))
            continue
        spot = _free_spot(o, house.rooms[o.room], taken, cfg, rng)
        if spot is None:
            raise InputError("synth.moved", f"no free floor spot for {o.class_name} {o.instance_id} in room {o.room}")
        c_new, R, turn = spot
        Rz = rot_z(turn)
        _move_mesh(house, o.instance_id, c_old, c_new, Rz)
        o.box_centre_m, o.box_rotation = c_new, R
        o.centroid_m = Rz @ (o.centroid_m - c_old) + c_new
        taken.append(_footprint(o))
        changes.append(ObjectChange(o.instance_id, o.class_name, o.room, "moved", c_old, c_new.copy(), turn))
    house.changes = changes
    return changes
