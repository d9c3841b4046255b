"""CPU rendering of a synthetic house with Open3D's RaycastingScene: colour, Kinect-like depth, masks.

One raycast per frame gives, per pixel, the hit triangle, its normal and the range. Colour is the
triangle's texture (bilinear lookup through its planar mapping) times its tint, lit by ambient
light plus two Lambert lights whose intensity and direction change over the sequence (from
another start direction, phase and intensity in each session, `session_lighting`). Depth goes
through a Kinect-like model: Gaussian noise with sigma = base + quadratic * z^2, quantisation in
disparity (1/N px for a projector baseline b, as a structured-light sensor), and no depth beyond
the range limits, at grazing incidence, at depth edges (with a probability) and at random pixels.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import open3d as o3d
from scipy import ndimage

from slam.synth.layout import House
from slam.types import CameraIntrinsics


@dataclass(frozen=True)
class RenderOutput:
    rgb: np.ndarray  # HxWx3 uint8
    depth_m: np.ndarray  # HxW float32, Kinect-like, 0 = no depth
    depth_clean_m: np.ndarray  # HxW float32, exact z of the first hit, 0 = no hit
    instance: np.ndarray  # HxW uint16, 0 = structure or nothing
    class_id: np.ndarray  # HxW uint8, see layout.CLASSES


@dataclass(frozen=True)
class Box2D:
    instance_id: int
    class_id: int
    box_xyxy: tuple[int, int, int, int]  # x_min, y_min, x_max, y_max, px, inclusive
    pixels: int
    visible_fraction: float
    truncated: bool


def depth_sigma_m(z_m: np.ndarray, cfg) -> np.ndarray:
    """The depth model's noise sigma at range z, m."""
    return cfg.depth_noise_base_m + cfg.depth_noise_quadratic_per_m * np.square(z_m)


def disparity_step_m(z_m: np.ndarray, fx_px: float, cfg) -> np.ndarray:
    """Depth step of the disparity quantisation at range z (0 when quantisation is off), m."""
    if cfg.depth_subpixel <= 0:
        return np.zeros_like(np.asarray(z_m, float))
    return np.square(z_m) / (fx_px * cfg.depth_baseline_m * cfg.depth_subpixel)


def apply_depth_model(z_clean: np.ndarray, cos_incidence: np.ndarray, hit: np.ndarray, fx_px: float, cfg, rng: np.random.Generator) -> np.ndarray:
    """Kinect-like depth from exact depth `z_clean` (m, HxW); returns float32 m with 0 = none."""
    z = z_clean.astype(np.float32)
    valid = hit & (z >= cfg.depth_min_range_m) & (z <= cfg.depth_max_range_m)
    valid &= cos_incidence >= np.cos(np.deg2rad(cfg.depth_max_incidence_deg))
    # depth edges: neighbours (right, down) whose depths differ by more than a fraction of depth
    zi = np.where(hit, z, np.float32(1e6))
    ratio = np.float32(cfg.depth_edge_jump_ratio)
    edge = np.zeros_like(valid)
    jump = np.abs(zi[:-1, :] - zi[1:, :]) > ratio * np.minimum(zi[:-1, :], zi[1:, :])
    edge[:-1, :] |= jump
    edge[1:, :] |= jump
    jump = np.abs(zi[:, :-1] - zi[:, 1:]) > ratio * np.minimum(zi[:, :-1], zi[:, 1:])
    edge[:, :-1] |= jump
    edge[:, 1:] |= jump
    flat = valid.reshape(-1)  # a view: dropping pixels below edits `valid`
    idx = np.flatnonzero(edge)
    flat[idx[rng.random(len(idx)) < cfg.depth_edge_dropout_prob]] = False
    n_random = rng.binomial(flat.size, cfg.depth_random_dropout_prob)
    flat[rng.integers(0, flat.size, n_random)] = False
    noisy = z + rng.standard_normal(z.shape, dtype=np.float32) * depth_sigma_m(z, cfg).astype(np.float32)
    if cfg.depth_subpixel > 0:  # z = f b / d with d rounded to 1/N px
        fbn = np.float32(fx_px * cfg.depth_baseline_m * cfg.depth_subpixel)
        with np.errstate(divide="ignore", invalid="ignore"):
            noisy = fbn / np.rint(fbn / noisy)
    valid &= np.isfinite(noisy) & (noisy >= cfg.depth_min_range_m) & (noisy <= cfg.depth_max_range_m)
    return np.where(valid, noisy, np.float32(0)).astype(np.float32, copy=False)


@dataclass(frozen=True)
class SessionLighting:
    """The lights of one session: key light azimuth at t = 0, phase and scale of the intensity."""

    azimuth0_deg: float  # direction of the key light at the first frame, deg from +x
    gain_phase_rad: float  # phase of the intensity variation, rad
    gain_scale: float  # overall intensity, ratio


FIRST_LIGHTING = SessionLighting(30.0, 0.0, 1.0)


def session_lighting(seed: int, session: int) -> SessionLighting:
    """Session 1: FIRST_LIGHTING; session K >= 2: drawn from rng (seed, 3, K): the key light at
    another azimuth (60-300 deg away), another intensity phase and 0.85-1.1 times the intensity."""
    if session == 1:
        return FIRST_LIGHTING
    d_az, phase, scale = np.random.default_rng([seed, 3, session]).uniform([60.0, 0.0, 0.85], [300.0, 2 * np.pi, 1.1])
    return SessionLighting(round(float((30.0 + d_az) % 360.0), 3), round(float(phase), 4), round(float(scale), 4))


class Renderer:
    """Renders frames of one house for one camera, lit as session cfg.session."""

    def __init__(self, house: House, camera: CameraIntrinsics, cfg, threads: int = 0) -> None:
        self.house, self.camera, self.cfg = house, camera, cfg
        self.lighting = session_lighting(cfg.seed, cfg.session)
        self._threads = threads  # ray-casting threads, 0 = all cores
        mesh = house.mesh
        self.scene = o3d.t.geometry.RaycastingScene(nthreads=self._threads)
        self.scene.add_triangles(
            o3d.core.Tensor(mesh.vertices_m.astype(np.float32)), o3d.core.Tensor(mesh.triangles.astype(np.uint32))
        )
        # objects only, for the visible fraction (all intersections along a ray)
        self.obj_tri = np.flatnonzero(mesh.instance > 0)
        self.obj_scene = o3d.t.geometry.RaycastingScene(nthreads=self._threads)
        self.obj_scene.add_triangles(
            o3d.core.Tensor(mesh.vertices_m.astype(np.float32)),
            o3d.core.Tensor(mesh.triangles[self.obj_tri].astype(np.uint32)),
        )
        H, W = camera.height, camera.width
        u, v = np.meshgrid(np.arange(W, dtype=np.float64), np.arange(H, dtype=np.float64))
        self.d_cam = np.stack([(u - camera.cx) / camera.fx, (v - camera.cy) / camera.fy, np.ones_like(u)], -1).reshape(-1, 3)
        self.d_norm = np.linalg.norm(self.d_cam, axis=1)
        self.d_cam_T = np.ascontiguousarray(self.d_cam.T.astype(np.float32))
        self.inv_d_norm = (1.0 / self.d_norm).astype(np.float32)
        S = house.atlas.shape[1]
        if S & (S - 1):
            raise ValueError(f"texture size must be a power of two, got {S}")
        self.S = S
        self.atlas_T = np.ascontiguousarray(house.atlas.reshape(-1, 3).T.astype(np.float32))
        self.tri_mat_base = mesh.material.astype(np.int64) * S * S
        self.tri_tint_T = np.ascontiguousarray(mesh.tint.T.astype(np.float32))
        corners = [mesh.vertices_m[mesh.triangles[:, k]] for k in range(3)]
        rows = []
        for ax in (mesh.u_axes, mesh.v_axes):
            c = [np.einsum("ij,ij->i", P, ax[:, :3]) + ax[:, 3] for P in corners]
            rows += [c[0], c[1] - c[0], c[2] - c[0]]
        self.tri_uv_T = np.ascontiguousarray(np.stack(rows).astype(np.float32))  # (6, n_tri), texels
        # lookup tables with a trailing "no hit" entry
        self.tri_inst = np.append(mesh.instance, 0).astype(np.uint16)
        self.tri_cls = np.append(mesh.class_id, 0).astype(np.uint8)
        self.n_tri = len(mesh.triangles)

    def _rays(self, T_world_cam: np.ndarray, d_cam_T: np.ndarray) -> tuple[o3d.core.Tensor, np.ndarray]:
        """Rays for camera directions d_cam_T (3,N); also returns the world directions (3,N).
        The rotation is applied with elementwise products and sums, in this order, not through
        BLAS: a BLAS kernel (FMA or not, its own summation order) is chosen per CPU, and its last
        bits moved hits and grey levels, so the images differed between an AVX2 and another CPU."""
        R, t = T_world_cam[:3, :3].astype(np.float32), T_world_cam[:3, 3].astype(np.float32)
        d_w = np.empty_like(d_cam_T)
        for i in range(3):
            d_w[i] = R[i, 0] * d_cam_T[0] + R[i, 1] * d_cam_T[1] + R[i, 2] * d_cam_T[2]
        rays = np.empty((d_cam_T.shape[1], 6), np.float32)
        rays[:, :3] = t
        rays[:, 3:] = d_w.T
        return o3d.core.Tensor.from_numpy(rays), d_w

    def lights(self, t_s: float) -> tuple[float, np.ndarray, np.ndarray]:
        """(gain, key direction, fill direction) at time t (unit vectors towards the lights)."""
        cfg, light = self.cfg, self.lighting
        gain = light.gain_scale * (1.0 + cfg.light_gain_amplitude * np.sin(2 * np.pi * t_s / cfg.light_period_s + light.gain_phase_rad))
        az = np.deg2rad(light.azimuth0_deg + cfg.light_azimuth_rate_deg_s * t_s)
        el = np.deg2rad(55.0)
        key = np.array([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)])
        el2 = np.deg2rad(25.0)
        fill = np.array([-np.cos(el2) * np.cos(az), -np.cos(el2) * np.sin(az), np.sin(el2)])
        return float(gain), key, fill

    def raycast(self, T_world_cam: np.ndarray, d_cam_T: np.ndarray | None = None):
        """(z (N,) float32 with inf for no hit, triangle ids (N,) with n_tri for no hit,
        normals (N,3), hit (N,), world directions (3,N), barycentric (a, b) (N,2) of the hit:
        p = (1-a-b) v0 + a v1 + b v2). Directions have z = 1 in the camera, so the ray parameter
        of a hit is its depth z."""
        d_cam_T = self.d_cam_T if d_cam_T is None else d_cam_T
        rays, d_w = self._rays(T_world_cam, d_cam_T)
        ans = self.scene.cast_rays(rays)
        z = ans["t_hit"].numpy()
        hit = np.isfinite(z)
        prim = np.where(hit, ans["primitive_ids"].numpy().astype(np.int64), self.n_tri)
        return z, prim, ans["primitive_normals"].numpy(), hit, d_w, ans["primitive_uvs"].numpy()

    def depth_grid(self, T_world_cam: np.ndarray, stride: int) -> np.ndarray:
        """Exact depth (m, 0 = no hit) on every `stride`-th pixel: what render() gives as
        depth_clean_m[::stride, ::stride], for a fraction of the cost."""
        H, W = self.camera.height, self.camera.width
        gv, gu = np.mgrid[0:H:stride, 0:W:stride]
        sel = (gv * W + gu).ravel()
        z, _, _, hit, _, _ = self.raycast(T_world_cam, np.ascontiguousarray(self.d_cam_T[:, sel]))
        return np.where(hit, z, np.float32(0)).reshape(gv.shape)

    def render(self, T_world_cam: np.ndarray, t_s: float, rng: np.random.Generator) -> RenderOutput:
        cam, cfg = self.camera, self.cfg
        H, W = cam.height, cam.width
        z, prim, normal, hit, d_w, bary = self.raycast(T_world_cam)
        zc = np.where(hit, z, np.float32(0))
        dx, dy, dz = d_w
        # incidence, and the normal's sign so that it faces the camera
        nT = normal.T
        nx, ny, nz = nT[0], nT[1], nT[2]
        cosang = (nx * dx + ny * dy + nz * dz) * self.inv_d_norm
        flip = np.where(cosang > 0, np.float32(-1), np.float32(1))
        cos_inc = np.abs(cosang)
        # texture lookup (bilinear, wrapping): texel coordinates interpolated from the triangle's
        # corners (its planar mapping evaluated there) with the hit's barycentric coordinates
        pid = np.where(hit, prim, 0)
        UV = np.take(self.tri_uv_T, pid, axis=1)  # (6, N)
        ba = np.ascontiguousarray(bary.T)
        tu = UV[0] + ba[0] * UV[1] + ba[1] * UV[2]
        tv = UV[3] + ba[0] * UV[4] + ba[1] * UV[5]
        u0 = np.floor(tu)
        v0 = np.floor(tv)
        fu = tu - u0
        fv = tv - v0
        S = self.S
        mask = S - 1
        iu0 = u0.astype(np.int64) & mask
        iv0 = v0.astype(np.int64) & mask
        iu1 = (iu0 + 1) & mask
        base = np.take(self.tri_mat_base, pid)
        r0 = base + iv0 * S
        r1 = base + ((iv0 + 1) & mask) * S
        A = self.atlas_T  # (3, M*S*S) float32
        c00 = np.take(A, r0 + iu0, axis=1)
        c01 = np.take(A, r0 + iu1, axis=1)
        top = c00 + (c01 - c00) * fu
        c10 = np.take(A, r1 + iu0, axis=1)
        c11 = np.take(A, r1 + iu1, axis=1)
        bot = c10 + (c11 - c10) * fu
        colour = top + (bot - top) * fv  # (3, N) albedo
        gain, key, fill = self.lights(t_s)
        kd = (nx * np.float32(key[0]) + ny * np.float32(key[1]) + nz * np.float32(key[2])) * flip
        fd = (nx * np.float32(fill[0]) + ny * np.float32(fill[1]) + nz * np.float32(fill[2])) * flip
        shade = np.float32(cfg.ambient) + np.float32(cfg.key_light) * np.maximum(kd, 0)
        shade += np.float32(cfg.fill_light) * np.maximum(fd, 0)
        shade *= np.float32(gain) * hit
        colour *= np.take(self.tri_tint_T, pid, axis=1)
        colour *= shade
        if cfg.colour_noise_std > 0:  # sensor noise, one draw per pixel for all three channels
            colour += rng.standard_normal(colour.shape[1], dtype=np.float32) * np.float32(cfg.colour_noise_std)
        np.clip(colour, 0, 255, out=colour)
        rgb = np.ascontiguousarray(np.rint(colour).astype(np.uint8).T).reshape(H, W, 3)
        depth_clean = zc.reshape(H, W)
        depth = apply_depth_model(depth_clean, cos_inc.reshape(H, W), hit.reshape(H, W), cam.fx, cfg, rng)
        return RenderOutput(
            rgb=rgb,
            depth_m=depth,
            depth_clean_m=depth_clean,
            instance=np.take(self.tri_inst, prim).reshape(H, W),
            class_id=np.take(self.tri_cls, prim).reshape(H, W),
        )

    def boxes(self, T_world_cam: np.ndarray, instance: np.ndarray) -> list[Box2D]:
        """2D boxes of the instance mask with visible fraction and truncation.

        visible fraction = rays (on every `visibility_stride_px`-th pixel) whose first hit is the
        object / rays of the same grid that pass through the object at all (occlusion ignored);
        truncated = a ray through a pixel on the image border passes through the object."""
        cfg = self.cfg
        H, W = instance.shape
        counts = np.bincount(instance.ravel(), minlength=1)
        slices = ndimage.find_objects(instance)
        present = [k for k in range(1, len(counts)) if counts[k] >= cfg.min_box_pixels]
        if not present:
            return []
        s = cfg.visibility_stride_px
        grid = np.zeros((H, W), bool)
        grid[::s, ::s] = True
        border = np.zeros((H, W), bool)
        border[0, :] = border[-1, :] = border[:, 0] = border[:, -1] = True
        sel = np.flatnonzero((grid | border).ravel())
        ans = self.obj_scene.list_intersections(self._rays(T_world_cam, self.d_cam_T[:, sel])[0])
        ray_ids = ans["ray_ids"].numpy().astype(np.int64)
        inst_hit = self.house.mesh.instance[self.obj_tri[ans["primitive_ids"].numpy().astype(np.int64)]].astype(np.int64)
        n_inst = int(self.house.mesh.instance.max()) + 1
        pairs = np.unique(ray_ids * n_inst + inst_hit)
        ray_of, inst_of = pairs // n_inst, pairs % n_inst
        on_grid = grid.ravel()[sel]
        any_count = np.bincount(inst_of[on_grid[ray_of]], minlength=n_inst)
        truncated = np.zeros(n_inst, bool)
        truncated[inst_of[border.ravel()[sel][ray_of]]] = True
        first = instance.ravel()[sel[on_grid]].astype(np.int64)
        first_count = np.bincount(first, minlength=n_inst)
        out = []
        cls_of = self.house.mesh.class_id
        inst_cls = np.zeros(n_inst, np.int64)
        inst_cls[self.house.mesh.instance] = cls_of
        for k in present:
            sl = slices[k - 1]
            vis = float(first_count[k] / any_count[k]) if any_count[k] > 0 else 1.0
            out.append(
                Box2D(
                    instance_id=k,
                    class_id=int(inst_cls[k]),
                    box_xyxy=(sl[1].start, sl[0].start, sl[1].stop - 1, sl[0].stop - 1),
                    pixels=int(counts[k]),
                    visible_fraction=round(min(vis, 1.0), 4),
                    truncated=bool(truncated[k]),
                )
            )
        return out
