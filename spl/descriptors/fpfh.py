"""`fpfh`: Open3D's Fast Point Feature Histogram at the pole centre, from the observation's points.

Source: Rusu, Blodow & Beetz, "Fast Point Feature Histograms (FPFH) for 3D registration", ICRA
2009, as Open3D computes it (`open3d.pipelines.registration.compute_fpfh_feature`): for a
point, three 11-bin histograms of the angles (alpha, phi, theta) between its normal and each
neighbour's (its SPFH), plus the distance-weighted mean of its neighbours' SPFHs; 33 values.
Open3D matches FPFH by nearest neighbour in Euclidean distance (its feature-matching RANSAC),
so the similarity here is minus the Euclidean distance.

The observation is the Pole-Image's cut: the points within `image.radius` of the pole centre
(horizontally), at most `image.below_ground` below the pole's ground level, in a pole frame (x,
y about the centre in W's axes, z the height above the ground level). The point the descriptor
is computed at is the pole's axis at the mean height of those points; it is added to the cloud,
and every normal, its own included, is estimated by Open3D (`estimate_normals`, radius and
neighbour cap `evaluate.fpfh_normal_radius`, `fpfh_normal_max_nn`) and oriented towards the
robot that made the scan (a normal's sign enters the angles). The feature's neighbourhood is
`evaluate.fpfh_radius` (0: the image radius) capped at `fpfh_max_nn` neighbours. The defaults
are the ratios of Open3D's registration tutorial (normal radius 2 voxels, 30 neighbours; feature
radius 5 voxels, 100 neighbours) at a 0.25 m "voxel", the feature radius widened to the cut.

What differs from the usual use: FPFH describes one keypoint, here the pole centre, of a small
pole-centred cut instead of every point of a scan for registration; the centre is not a
measured point, so its normal comes from the pole surface around it; an observation with no
points (or no neighbour within the radius) has the zero descriptor.
"""

from __future__ import annotations

import numpy as np

from spl.descriptors.base import Descriptor, PointBatch

BINS = 33


def _open3d():
    import open3d as o3d  # imported where used: stages that score no fpfh never load Open3D

    return o3d


def axis_point(points: np.ndarray) -> np.ndarray:
    """The point the descriptor is computed at: the pole axis at the points' mean height."""
    return np.array([0.0, 0.0, float(points[:, 2].mean())])


def cloud_with_centre(
    points: np.ndarray, centre: np.ndarray, robot: np.ndarray, normal_radius: float, normal_max_nn: int
):
    """Open3D cloud of `centre` (index 0) and the points (pole frame), normals estimated and
    oriented towards `robot`."""
    o3d = _open3d()
    cloud = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(np.vstack([centre, points]).astype(np.float64)))
    cloud.estimate_normals(o3d.geometry.KDTreeSearchParamHybrid(radius=normal_radius, max_nn=normal_max_nn))
    cloud.orient_normals_towards_camera_location(np.asarray(robot, dtype=np.float64))
    return cloud


def describe_cloud(
    points: np.ndarray,
    robot: np.ndarray,
    radius: float,
    max_nn: int,
    normal_radius: float,
    normal_max_nn: int,
) -> np.ndarray:
    """(33,) float32 FPFH at the pole centre of one observation's (N, 3) points in the pole frame;
    `robot` (3,) is where the scan was made, in the same frame."""
    points = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    if len(points) == 0:
        return np.zeros(BINS, dtype=np.float32)
    o3d = _open3d()
    cloud = cloud_with_centre(points, axis_point(points), robot, normal_radius, normal_max_nn)
    search = o3d.geometry.KDTreeSearchParamHybrid(radius=radius, max_nn=max_nn)
    feature = o3d.pipelines.registration.compute_fpfh_feature(cloud, search, [0])
    return np.asarray(feature.data, dtype=np.float32)[:, 0]


def similarity(query: np.ndarray, database: np.ndarray) -> np.ndarray:
    """(Q, D) minus the Euclidean distance between descriptors (higher is more alike)."""
    from scipy.spatial.distance import cdist

    # pair by pair, not |q|^2 + |d|^2 - 2 q.d: equal descriptors must tie exactly (the tie rule)
    return -cdist(np.asarray(query, dtype=np.float64), np.asarray(database, dtype=np.float64))


class Fpfh(Descriptor):
    name = "fpfh"
    reads = "points"

    def __init__(self, radius: float, max_nn: int = 100, normal_radius: float = 0.5, normal_max_nn: int = 30):
        self.feature = (radius, max_nn, normal_radius, normal_max_nn)

    @classmethod
    def from_config(cls, config) -> Fpfh:
        ev = config.evaluate
        return cls(ev.fpfh_radius or config.image.radius, ev.fpfh_max_nn, ev.fpfh_normal_radius, ev.fpfh_normal_max_nn)

    def describe(self, batch: PointBatch) -> np.ndarray:
        if not len(batch):
            return np.zeros((0, BINS), dtype=np.float32)
        return np.stack([describe_cloud(c, r, *self.feature) for c, r in zip(batch.clouds, batch.robots)])

    def similarity(self, query: np.ndarray, database: np.ndarray) -> np.ndarray:
        return similarity(query, database)
