"""Where the robot localises: places along a test session's route and the poles it observes there.

A place is a test-session scan (of those 03 cut observations from, `track.view_spacing_m`; the
stage passes only those), one every `localize.stride_m` of travelled distance (the first scan
of the session, then the first scan at least `stride_m` further along the route than the last
place). The poles observed there are 03_track's observations of that scan and of the
`localize.window - 1` scans before it, or of every scan of the last `localize.window_m` metres of
travel (one per track: the nearest observation), every one, whether or not its track was matched
to a landmark: a real robot cannot tell which of its poles the map holds. Their positions are put
into the place's robot frame with the poses 01_decode gives every scan, so the pose to recover is
the scan's; an earlier scan's poles go through the robot's odometry from that scan to the place,
01's relative motion with noise (`Odometry`): each scan-to-scan step of length d gets Gaussian
errors of sd `translation` x d along each axis and `yaw_deg_per_m` x d degrees of heading, drawn
per place from its own stream, so a longer window carries more drift.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pandas as pd


@dataclass(frozen=True)
class Odometry:
    """The noise model of the robot's relative motion (see the module doc)."""

    translation: float = 0.0  # sd per axis, as a share of each step's length
    yaw_deg_per_m: float = 0.0  # sd of each step's heading error, degrees per metre of the step
    seed: int = 0

    def rng(self, session_index: int, place: int) -> np.random.Generator:
        return np.random.default_rng([self.seed, ODOMETRY_STREAM, session_index, int(place)])


ODOMETRY_STREAM = 13

PLACE_COLUMNS = ["place", "session", "utime", "x", "y", "yaw", "route_m"]


def places(scans: pd.DataFrame, session: str, stride_m: float) -> pd.DataFrame:
    """One row per place of `session` (PLACE_COLUMNS; `route_m` the distance travelled to it)."""
    mine = scans[scans["session"] == session].sort_values("utime", kind="stable")
    if mine.empty:
        return pd.DataFrame({c: pd.Series(dtype=float) for c in PLACE_COLUMNS})
    xy = mine[["x", "y"]].to_numpy(np.float64)
    route = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(xy, axis=0).T))])
    picked, last = [], -np.inf
    for index, travelled in enumerate(route):  # one pass over the scans' distances, not their points
        if travelled - last >= stride_m or not picked:
            picked.append(index)
            last = travelled
    chosen = mine.iloc[picked]
    return pd.DataFrame(
        {
            "place": np.arange(len(chosen), dtype=np.int64),
            "session": session,
            "utime": chosen["utime"].to_numpy(np.int64),
            "x": chosen["x"].to_numpy(np.float64),
            "y": chosen["y"].to_numpy(np.float64),
            "yaw": chosen["yaw"].to_numpy(np.float64),
            "route_m": route[picked],
        }
    )


def observed_poles(
    places_frame: pd.DataFrame,
    scans: pd.DataFrame,
    observations: pd.DataFrame,
    window: int,
    window_m: float = 0.0,
    odometry: Odometry = Odometry(),
) -> pd.DataFrame:
    """Every place's observed poles: its observations' columns plus `place`, `row` (the observation's
    row: its image and embedding) and `rx`, `ry` (the pole in the place's robot frame, through the
    noisy odometry for an earlier scan's).

    `row` is the observation's position in `observations`, or, where the frame already carries a
    `row` column (a view: some of the observations, `view_of`), that column: a filtered frame's own
    positions would name other observations' images."""
    obs = observations.reset_index(drop=True)
    if "row" not in obs:
        obs = obs.assign(row=np.arange(len(obs), dtype=np.int64))
    blocks = []
    for session_index, (session, mine) in enumerate(places_frame.groupby("session", sort=False)):
        route = scans[scans["session"] == session].sort_values("utime", kind="stable")
        times = route["utime"].to_numpy(np.int64)
        poses = route[["x", "y", "yaw"]].to_numpy(np.float64)
        travelled = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(poses[:, :2], axis=0).T))])
        position = np.searchsorted(times, mine["utime"].to_numpy(np.int64))
        by_count = np.maximum(position - (window - 1), 0)
        by_distance = (
            np.searchsorted(travelled, travelled[position] - window_m, side="left") if window_m > 0 else position
        )
        first = np.minimum(by_count, by_distance)  # the window's earliest scan
        seen = obs[obs["session"] == session]
        for place, lo, hi in zip(mine["place"], first, position, strict=True):
            held = seen[(seen["utime"] >= times[lo]) & (seen["utime"] <= times[hi])]
            held = held.sort_values(["track_id", "range", "obs_id"], kind="stable").drop_duplicates("track_id")
            relative = odometry_poses(poses[lo : hi + 1], odometry, odometry.rng(session_index, place))
            scan = np.searchsorted(times[lo : hi + 1], held["utime"].to_numpy(np.int64))
            rx, ry = in_place_frame(held[["x", "y"]].to_numpy(np.float64), poses[lo + scan], relative[scan])
            blocks.append(held.assign(place=int(place), rx=rx, ry=ry))
    if not blocks:
        return obs.iloc[:0].assign(place=pd.Series(dtype="int64"), rx=pd.Series(dtype=float), ry=pd.Series(dtype=float))
    return pd.concat(blocks, ignore_index=True).sort_values(["session", "place", "obs_id"], kind="stable")


def view_of(observations: pd.DataFrame, keep: np.ndarray) -> pd.DataFrame:
    """The observations a view keeps (`keep`, a mask over them), each with its `row` in the whole
    table, for `observed_poles`."""
    rows = np.arange(len(observations), dtype=np.int64)
    return observations.reset_index(drop=True).assign(row=rows)[np.asarray(keep, bool)]


def odometry_poses(poses: np.ndarray, odometry: Odometry, rng: np.random.Generator) -> np.ndarray:
    """(m, 3) pose (x, y, yaw) of each scan of a window in the frame of its last one (the place), as
    the robot's odometry tells it: the true relative steps, each with the model's noise. Exact
    (no noise drawn) for the place itself and where the model is zero."""
    m = len(poses)
    out = np.zeros((m, 3))
    if m == 1:
        return out
    # each step k -> k+1 in the frame of scan k: (dx, dy, dyaw)
    c, s = np.cos(poses[:-1, 2]), np.sin(poses[:-1, 2])
    d = np.diff(poses[:, :2], axis=0)
    step = np.stack([c * d[:, 0] + s * d[:, 1], -s * d[:, 0] + c * d[:, 1], _wrap(np.diff(poses[:, 2]))], axis=1)
    length = np.hypot(step[:, 0], step[:, 1])
    if odometry.translation or odometry.yaw_deg_per_m:
        noise = rng.standard_normal((m - 1, 3))
        step[:, :2] += noise[:, :2] * (odometry.translation * length)[:, None]
        step[:, 2] += noise[:, 2] * np.radians(odometry.yaw_deg_per_m) * length
    # walk back from the place: pose of scan k in the place's frame
    for k in range(m - 2, -1, -1):  # one step per scan of the window (tens), not per point
        x1, y1, yaw1 = out[k + 1]
        # scan k+1 seen from scan k is `step[k]`; so scan k seen from the place is (k+1) o step[k]^-1
        ck, sk = np.cos(step[k, 2]), np.sin(step[k, 2])
        ix, iy = -(ck * step[k, 0] + sk * step[k, 1]), -(-sk * step[k, 0] + ck * step[k, 1])
        c1, s1 = np.cos(yaw1), np.sin(yaw1)
        out[k] = [x1 + c1 * ix - s1 * iy, y1 + s1 * ix + c1 * iy, _wrap(yaw1 - step[k, 2])]
    return out


def in_place_frame(world_xy: np.ndarray, scan_poses: np.ndarray, relative: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Poles seen from scans at world poses `scan_poses` (x, y, yaw), put into the place's frame
    through each scan's pose in it (`relative`): world -> that scan's frame -> the place's."""
    c, s = np.cos(scan_poses[:, 2]), np.sin(scan_poses[:, 2])
    dx, dy = world_xy[:, 0] - scan_poses[:, 0], world_xy[:, 1] - scan_poses[:, 1]
    sx, sy = c * dx + s * dy, -s * dx + c * dy  # in the scan's own frame
    c, s = np.cos(relative[:, 2]), np.sin(relative[:, 2])
    return relative[:, 0] + c * sx - s * sy, relative[:, 1] + s * sx + c * sy


def _wrap(angle):
    return np.pi - np.mod(np.pi - np.asarray(angle, np.float64), 2 * np.pi)
