"""The NCLT HDL-32E as the twin casts it: rays, body-fixed occluders, noise, dropout, intensity.

Measured on the real scan (spl/data/nclt_sample, 23,546 points) and modelled here:

- Elevations: `spl.geometry.sensor.LASER_ELEVATION_DEG` (upside-down mount), apex at body (0, 0, -1.03).
- Azimuth: every laser's returns are spaced 0.122 deg (median), i.e. ~2950 firings a turn.
- Rear blind sector: no laser returns anything in azimuth 173..193 deg (behind the robot,
  azimuth = atan2(y_right, x_forward) in the body frame), not even the down-looking lasers
  whose ground is 5 m away, so something on the robot closer than the 2 m blanking blocks
  it (the Segway's mast/handle bar). The partial coverage of single lasers seen in the real
  scan (e.g. laser 31: 1856 points, ~226 deg) is that sector plus returns lost on dark or
  grazing ground (asphalt in front of the robot), not a partial revolution.
- Rear fixture: a body-fixed object 2.0-2.2 m behind the sensor, 0.2-0.5 m to the right,
  1.0-1.45 m above the ground, returns in every laser between +12 and 0 deg (348 points).
- Near-range blanking: no return closer than 2.00 m (minimum measured 1.9986 m).
- Lost returns: a return survives with a probability that falls off with the received
  signal reflectivity*cos(incidence)*(20 m / range)^2 (soft threshold), and a small random
  dropout; this is what thins the ground beyond ~15 m and at grazing incidence.
- Lost ground (`ground_loss_share`, fitted to the real scan: a quarter of the ground): patches
  of ground that return nothing (wet, dark or specular), so that the lowest lasers lose whole
  stretches of ground as in the real scan, where a smooth return probability thins them evenly.
- Foliage: crowns are clumps of closed surfaces; a beam goes through a clump with
  probability foliage_transmission (leaf gaps), so crowns return from inside and let part
  of the beams reach what is behind, as real leafy crowns do.
- Intensity: high and often saturated in the real scan (median 255, 61 % at 255, 5th
  percentile 155), increasing with range because near returns are mostly grazing ground.

Not modelled (documented simplifications): motion distortion within one revolution (at most
~0.15 m at 1.5 m/s), multiple returns per pulse, beam divergence, people moving during a
session (each session's scene is static), rain/snow.
"""

from __future__ import annotations

import functools
import os
from dataclasses import dataclass

import numpy as np

# The study casts rays and never opens Open3D's browser viewer: without this, importing Open3D
# in a notebook kernel starts its WebRTC visualizer and prints a banner into the notebook.
os.environ.setdefault("OPEN3D_DISABLE_WEB_VISUALIZER", "true")

import open3d as o3d  # noqa: E402

from spl.config.twin import TwinConfig
from spl.geometry import frames, sensor
from spl.twin.meshes import CLASS_ID, REFLECTIVITY

#: Body-frame box of the rear fixture (m): x, y, z ranges (z down: -1.45..-1.0 is 1.0..1.45 m up).
REAR_FIXTURE_BOX = np.array([[-2.2, -2.0], [0.2, 0.5], [-1.45, -1.0]])
ROBOT_OBJECT_ID = 99_999
OCCLUDER_OBJECT_ID = 99_998  # an `Occluders` box's returns


@dataclass(frozen=True)
class Occluders:
    """Upright boxes in W that are not in the scene's mesh, cast as if they were: a ray that meets
    one before the scene returns from it (the range sweep's occluders, spl/stages/sweep/occluders.py).

    Each row of `boxes`: centre x, y, base z, yaw (of its length axis), length, width, height."""

    boxes: np.ndarray  # (k, 7)
    cls: np.ndarray  # (k,) class id (CLASS_ID) of its returns
    reflectivity: np.ndarray  # (k,)

    def hits(self, origin: np.ndarray, dirs: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(entry distance, |cos| of incidence, box index) of each ray's nearest box (inf, 0, -1: none).

        An upright box can only be met by a ray whose azimuth lies within its footprint's, as seen
        from the origin; the slab test runs on those rays alone (a sweep scan's tens of thousands
        of rays, a box a few degrees wide)."""
        origin = np.asarray(origin, np.float64)
        dirs = np.asarray(dirs, np.float64)
        t = np.full(len(dirs), np.inf)
        cos = np.zeros(len(dirs))
        which = np.full(len(dirs), -1, np.int64)
        azimuth = np.arctan2(dirs[:, 1], dirs[:, 0])
        for i, (x, y, z0, yaw, length, width, height) in enumerate(self.boxes):
            c, s = np.cos(yaw), np.sin(yaw)
            to_box = np.array([[c, s, 0.0], [-s, c, 0.0], [0.0, 0.0, 1.0]])  # W -> the box's axes
            box = np.array([[-length / 2, length / 2], [-width / 2, width / 2], [z0, z0 + height]])
            local = to_box @ (origin - [x, y, 0.0])
            rays = self._within_footprint(azimuth, local, to_box, box, origin, x, y)
            t_i, cos_i = _ray_box(local, dirs[rays] @ to_box.T, box)
            nearer = t_i < t[rays]
            hit = rays[nearer]
            t[hit], cos[hit], which[hit] = t_i[nearer], cos_i[nearer], i
        return t, cos, which

    @staticmethod
    def _within_footprint(azimuth, local, to_box, box, origin, x, y) -> np.ndarray:
        """The rays whose azimuth lies within the box's footprint's (every ray from inside it)."""
        if abs(local[0]) <= box[0, 1] and abs(local[1]) <= box[1, 1]:
            return np.arange(len(azimuth))
        corners = np.array([[u, v, 0.0] for u in box[0] for v in box[1]]) @ to_box  # box axes -> W
        centre = np.arctan2(y - origin[1], x - origin[0])
        corner_azimuth = np.arctan2(corners[:, 1] + y - origin[1], corners[:, 0] + x - origin[0])
        spread = np.remainder(corner_azimuth - centre + np.pi, 2 * np.pi) - np.pi  # < pi wide: the origin is outside
        offset = np.remainder(azimuth - centre + np.pi, 2 * np.pi) - np.pi
        return np.flatnonzero((offset >= spread.min() - 1e-9) & (offset <= spread.max() + 1e-9))


@dataclass
class RayPattern:
    """The constant part of a scan: ray directions in the body frame and body-fixed hits."""

    dirs_body: np.ndarray  # (R, 3) unit directions, column-major over (azimuth, laser)
    laser: np.ndarray  # (R,) uint8 laser id
    blind: np.ndarray  # (R,) bool: blocked by the robot (no return at all)
    fixture_t: np.ndarray  # (R,) range to the rear fixture (inf: not hit)
    fixture_cos: np.ndarray  # (R,) |cos incidence| on the fixture

    @classmethod
    def build(cls, cfg: TwinConfig) -> RayPattern:
        n_cols = int(round(360.0 / cfg.azimuth_step_deg))
        az = np.radians(np.arange(n_cols) * 360.0 / n_cols)
        lasers = np.arange(cfg.n_lasers)
        el = np.radians(sensor.LASER_ELEVATION_DEG[lasers])
        a, e = np.meshgrid(az, el, indexing="ij")  # firing order: one column of all lasers
        a, e = a.ravel(), e.ravel()
        # Body frame: x forward, y right, z down; elevation is positive up (-z).
        dirs = np.column_stack([np.cos(e) * np.cos(a), np.cos(e) * np.sin(a), -np.sin(e)])
        laser = np.tile(lasers, n_cols).astype(np.uint8)
        half = np.radians(cfg.rear_blind_width_deg) / 2
        delta = np.angle(np.exp(1j * (a - np.radians(cfg.rear_blind_center_deg))))
        blind = np.abs(delta) < half
        if cfg.rear_fixture:
            t, cos = _ray_box(sensor.SENSOR_ORIGIN_BODY, dirs, REAR_FIXTURE_BOX)
        else:
            t, cos = np.full(len(dirs), np.inf), np.zeros(len(dirs))
        return cls(dirs, laser, blind, t, cos)

    @functools.cached_property
    def azimuth(self) -> np.ndarray:
        """(R,) each ray's azimuth in the body frame (rad, atan2(y_right, x_forward))."""
        return np.arctan2(self.dirs_body[:, 1], self.dirs_body[:, 0])

    @functools.cached_property
    def by_azimuth(self) -> tuple[np.ndarray, np.ndarray]:
        """(the ray indices in order of azimuth, their azimuths sorted): a sector's rays by search."""
        order = np.argsort(self.azimuth, kind="stable")
        return order, self.azimuth[order]

    @functools.cached_property
    def azimuth_step(self) -> float:
        """The angle between neighbouring firing columns (rad)."""
        return 2 * np.pi / max(len(np.unique(np.round(self.azimuth, 6))), 1)

    def subset(self, rays: np.ndarray) -> RayPattern:
        """The pattern of the given rays only (indices into this one, in increasing order)."""
        return RayPattern(
            self.dirs_body[rays], self.laser[rays], self.blind[rays], self.fixture_t[rays], self.fixture_cos[rays]
        )


def _ray_box(origin: np.ndarray, dirs: np.ndarray, box: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Slab test: entry distance of each ray into an axis-aligned box and |cos| at entry."""
    with np.errstate(divide="ignore", invalid="ignore"):
        inv = 1.0 / dirs
        t0 = (box[:, 0] - origin) * inv
        t1 = (box[:, 1] - origin) * inv
    lo, hi = np.minimum(t0, t1), np.maximum(t0, t1)
    lo = np.where(np.isnan(lo), -np.inf, lo)
    hi = np.where(np.isnan(hi), np.inf, hi)
    t_in, t_out = lo.max(1), hi.min(1)
    axis = lo.argmax(1)
    hit = (t_in <= t_out) & (t_in > 0)
    t = np.where(hit, t_in, np.inf)
    cos = np.abs(dirs[np.arange(len(dirs)), axis])
    return t, cos


class Caster:
    """A session's scene in an Open3D RaycastingScene, cast with the HDL-32E pattern."""

    def __init__(self, scene_arrays: dict[str, np.ndarray], cfg: TwinConfig, nthreads: int = 0):
        self.cfg = cfg
        self.nthreads = nthreads  # 0: all cores; workers get a share so they do not oversubscribe
        self.pattern = RayPattern.build(cfg)
        self.scene = o3d.t.geometry.RaycastingScene()
        self.scene.add_triangles(
            o3d.core.Tensor(np.ascontiguousarray(scene_arrays["vertices"], dtype=np.float32)),
            o3d.core.Tensor(np.ascontiguousarray(scene_arrays["triangles"], dtype=np.uint32)),
        )
        self.tri_object = scene_arrays["tri_object"]
        self.tri_class = scene_arrays["tri_class"]
        self.reflectivity = REFLECTIVITY[scene_arrays["tri_material"]]

    def _cast(self, rays: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        hit = self.scene.cast_rays(o3d.core.Tensor(rays), nthreads=self.nthreads)
        prim = hit["primitive_ids"].numpy().astype(np.int64)
        return hit["t_hit"].numpy().astype(np.float64), prim, hit["primitive_normals"].numpy()

    def _through_foliage(self, rays, t, prim, normal, rng) -> None:
        """Let beams pass leaf gaps: a beam enters a crown clump's surface and goes on through
        it with probability foliage_transmission (the clump's far side never stops it).

        Updates t, prim, normal in place; a few extra casts on the (small) subset of rays
        that went through, never a loop over rays.
        """
        crown = CLASS_ID["tree_crown"]

        def passing(idx: np.ndarray) -> np.ndarray:
            idx = idx[np.isfinite(t[idx])]
            idx = idx[self.tri_class[prim[idx]] == crown]
            # Outward-wound clumps: a normal along the beam is the far side, left freely.
            leaving = np.einsum("ij,ij->i", normal[idx], rays[idx, 3:]) > 0
            return idx[leaving | (rng.random(len(idx)) < self.cfg.foliage_transmission)]

        active = passing(np.arange(len(t)))
        for _ in range(8):
            if not len(active):
                break
            sub = rays[active].copy()
            start = t[active] + 1e-3
            sub[:, :3] += sub[:, 3:] * start[:, None].astype(np.float32)
            t2, p2, n2 = self._cast(sub)
            t[active], prim[active], normal[active] = start + t2, p2, n2
            active = passing(active)

    def scan(
        self,
        xyz_w: np.ndarray,
        rpy_w: np.ndarray,
        rng: np.random.Generator,
        rays: np.ndarray | None = None,
        occluders: Occluders | None = None,
    ) -> dict[str, np.ndarray]:
        """One scan at a body pose in W: body-frame points, intensity, laser, object id, class, and
        the index of the ray each return came from.

        `rays` (indices into the pattern, increasing) casts only those rays; every ray's outcome
        is drawn independently, so a subset is distributed as the same rays of a whole scan
        (the range sweep casts only the rays that can reach near its pole). `occluders` are cast
        as if they were in the scene; they draw nothing, so every ray they do not block returns
        the same point as without them (only the intensity noise, drawn last over the returns
        kept, shifts with their number).
        """
        cfg = self.cfg
        pat = self.pattern if rays is None else self.pattern.subset(rays)
        ray_index = np.arange(len(pat.laser)) if rays is None else np.asarray(rays)
        m = frames.body_to_world_matrix(xyz_w, rpy_w)
        origin = m[:3, :3] @ sensor.SENSOR_ORIGIN_BODY + m[:3, 3]
        dirs_w = frames.transform(pat.dirs_body, m[:3, :3])
        rays = np.empty((len(dirs_w), 6), dtype=np.float32)
        rays[:, :3] = origin
        rays[:, 3:] = dirs_w
        t, prim, normal = self._cast(rays)
        if cfg.foliage_transmission > 0:
            self._through_foliage(rays, t, prim, normal, rng)
        found = np.isfinite(t)
        prim = np.where(found, prim, 0)
        cos = np.abs(np.einsum("ij,ij->i", normal, dirs_w))
        refl = self.reflectivity[prim]
        obj = self.tri_object[prim].astype(np.uint32)
        cls = self.tri_class[prim]
        if occluders is not None and len(occluders.boxes):
            t_box, cos_box, box = occluders.hits(origin, dirs_w)
            nearer = t_box < t
            t, cos = np.where(nearer, t_box, t), np.where(nearer, cos_box, cos)
            refl = np.where(nearer, occluders.reflectivity[box], refl)
            obj = np.where(nearer, OCCLUDER_OBJECT_ID, obj).astype(np.uint32)
            cls = np.where(nearer, occluders.cls[box], cls).astype(np.uint8)
        # The robot's own fixture is in front of whatever the scene offers behind it.
        fix = pat.fixture_t < t
        if fix.any():
            t = np.where(fix, pat.fixture_t, t)
            cos = np.where(fix, pat.fixture_cos, cos)
            refl = np.where(fix, 0.5, refl)
            obj = np.where(fix, ROBOT_OBJECT_ID, obj).astype(np.uint32)
            cls = np.where(fix, CLASS_ID["robot"], cls).astype(np.uint8)
        r = t + rng.normal(0.0, cfg.range_noise_m, len(t))
        max_r = min(cfg.max_range_m, 99.99)  # the format holds +-100 m per axis
        keep = np.isfinite(t) & ~pat.blind & (r >= cfg.min_range_m) & (r <= max_r) & (refl > 0)
        signal = np.maximum(refl * cos * (20.0 / np.maximum(r, 0.1)) ** 2, 1e-9)
        if cfg.signal_threshold > 0:
            p_keep = 1.0 / (1.0 + (cfg.signal_threshold / signal) ** 3)
        else:
            p_keep = np.ones(len(t))
        keep &= rng.random(len(t)) < p_keep * (1.0 - cfg.dropout_prob)
        r, cos, refl = r[keep], cos[keep], refl[keep]
        xyz = sensor.SENSOR_ORIGIN_BODY + pat.dirs_body[keep] * r[:, None]
        w = cfg.intensity_incidence_weight
        intensity = 255.0 * cfg.intensity_gain * refl * ((1 - w) + w * cos)
        intensity = np.clip(np.rint(intensity + rng.normal(0, cfg.intensity_noise, len(r))), 1, 255).astype(np.uint8)
        return {
            "xyz": xyz,
            "intensity": intensity,
            "laser": pat.laser[keep],
            "object_id": obj[keep],
            "class": cls[keep],
            "ray": ray_index[keep],
            "n_rays": len(t),
        }
