"""The training session's tracks, split by track (never by observation) into roles.

- `train`: the tracks every method trains on (SL's classes, CL's pairs);
- `validation`: held out, scored during training with a retrieval protocol that mirrors the
  test one (below); early stopping and the checkpoint choice read it, nothing trains on it;
- `unseen`: held out and used for nothing at all, so the test protocol can report landmarks
  no encoder ever saw (and that no model selection looked at) apart from the seen ones;
- `too_few_views`: tracks with fewer than `train.min_track_observations` distinct scans;
- with `train.split: region`, first `new_area`: the tracks of whole stretches of the
  route (`region_block_m` of travel each, drawn at random until `region_share` of the eligible
  tracks are in them), never trained or validated on; and `buffer`: the tracks any of whose
  observations lies nearer than `region_buffer_m` to a held-out track's, used for nothing, so that
  no trained or validation image shares ground or neighbours with a held-out pole's (two image
  discs of radius r do not touch beyond 2 r). Validation and unseen tracks are then drawn from the
  rest, the trained area.

The split is drawn once from the study's seed, the same for every training seed, so the
training seeds differ only in the encoders' own randomness.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pandas as pd

ROLES = ("train", "validation", "unseen", "too_few_views", "new_area", "buffer")
SPLIT_STREAM = 12  # the split's random stream: default_rng([seed, SPLIT_STREAM])
REGION_STREAM = 13  # the held-out area's: default_rng([seed, REGION_STREAM])


@dataclass(frozen=True)
class Region:
    """`train.split: region`'s parameters, resolved (the buffer in metres)."""

    share: float
    block_m: float
    buffer_m: float


def split_tracks(
    observations: pd.DataFrame,
    session: str,
    min_observations: int,
    validation_share: float,
    unseen_share: float,
    seed: int,
    region: Region | None = None,
) -> pd.DataFrame:
    """track_id, role of every track of `session` (sorted by track_id)."""
    obs = observations[observations["session"] == session]
    scans_per_track = obs.groupby("track_id")["utime"].nunique().sort_index()
    eligible = scans_per_track.index[scans_per_track >= min_observations].to_numpy(np.int64)
    held = np.zeros(0, np.int64), np.zeros(0, np.int64)
    if region is not None:
        held = hold_out_region(obs, eligible, region, seed)
        eligible = eligible[~np.isin(eligible, np.concatenate(held))]
    order = np.random.default_rng([seed, SPLIT_STREAM]).permutation(len(eligible))
    n_val = int(round(validation_share * len(eligible)))
    n_unseen = int(round(unseen_share * len(eligible)))
    role = np.full(len(eligible), "train", dtype=object)
    role[order[:n_val]] = "validation"
    role[order[n_val : n_val + n_unseen]] = "unseen"
    frame = pd.DataFrame({"track_id": scans_per_track.index.to_numpy(np.int64), "role": "too_few_views"})
    frame.loc[frame["track_id"].isin(eligible), "role"] = role  # both in track_id order
    frame.loc[frame["track_id"].isin(held[0]), "role"] = "new_area"
    frame.loc[frame["track_id"].isin(held[1]), "role"] = "buffer"
    return frame


def route_positions(obs: pd.DataFrame) -> np.ndarray:
    """(S, 2) the session's sensor positions in time order, from its observations (pole centre
    less range along the bearing): the route the area is cut along."""
    first = obs.sort_values(["utime", "obs_id"], kind="stable").drop_duplicates("utime")
    bearing, distance = first["bearing"].to_numpy(np.float64), first["range"].to_numpy(np.float64)
    return first[["x", "y"]].to_numpy(np.float64) - distance[:, None] * np.column_stack(
        [np.cos(bearing), np.sin(bearing)]
    )


def hold_out_region(
    obs: pd.DataFrame, eligible: np.ndarray, region: Region, seed: int
) -> tuple[np.ndarray, np.ndarray]:
    """(new-area tracks, buffer tracks) of one session's eligible tracks: whole `block_m`
    stretches of the route drawn at random until `share` of the tracks lie in them (a track lies
    where its mean centre is nearest the route), then every other track with an observation
    nearer than `buffer_m` to a held-out track's observation."""
    from scipy.spatial import cKDTree

    mine = obs[obs["track_id"].isin(eligible)]
    if mine.empty:
        return np.zeros(0, np.int64), np.zeros(0, np.int64)
    route = route_positions(obs)
    along = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(route, axis=0), axis=1))])
    centres = mine.groupby("track_id")[["x", "y"]].mean()
    block = np.floor(along[cKDTree(route).query(centres.to_numpy())[1]] / region.block_m).astype(np.int64)
    blocks = np.unique(block)
    picked, held = [], 0
    for b in np.random.default_rng([seed, REGION_STREAM]).permutation(blocks):
        if held >= region.share * len(centres):
            break
        picked.append(b)
        held += int((block == b).sum())
    new_area = centres.index.to_numpy(np.int64)[np.isin(block, picked)]
    inside = mine[mine["track_id"].isin(new_area)]
    outside = mine[~mine["track_id"].isin(new_area)]
    if inside.empty or outside.empty:
        return new_area, np.zeros(0, np.int64)
    near = cKDTree(inside[["x", "y"]].to_numpy()).query(outside[["x", "y"]].to_numpy())[0] < region.buffer_m
    return new_area, np.unique(outside["track_id"].to_numpy(np.int64)[near])


def pole_spacing(obs: pd.DataFrame) -> float:
    """The median distance from a track's mean centre to the nearest other track's (m)."""
    from scipy.spatial import cKDTree

    centres = obs.groupby("track_id")[["x", "y"]].mean().to_numpy()
    if len(centres) < 2:
        return 0.0
    return float(np.median(cKDTree(centres).query(centres, k=2)[0][:, 1]))


@dataclass
class ValidationSet:
    """Retrieval within the training session: one database observation per validation track and
    up to `max_queries` of its sparsest observations from other scans as queries."""

    db_rows: np.ndarray  # rows into observations / images
    db_labels: np.ndarray  # track ids
    query_rows: np.ndarray
    query_labels: np.ndarray

    def __len__(self) -> int:
        return len(self.db_rows)

    def recall(self, db_embeddings: np.ndarray, query_embeddings: np.ndarray) -> dict[str, float]:
        """val_r1, val_r5, val_r10 (%): each query's track among the database entries, ties pessimistic."""
        from spl.retrieval.protocol import correct_ranks, recall_at

        ranks = correct_ranks(query_embeddings, db_embeddings, self.query_labels, self.db_labels)
        return dict(zip(("val_r1", "val_r5", "val_r10"), map(float, recall_at(ranks, [1, 5, 10]))))


def validation_set(
    observations: pd.DataFrame, session: str, tracks: np.ndarray, spl_max_points: int, max_queries: int, seed: int
) -> ValidationSet:
    """Fixed for the whole training (one draw from `seed`), so every epoch is scored alike.

    Queries are the track's SPL observations (fewer than `spl_max_points` points) from scans
    other than the database one, as in the test protocol; a track without any gives its
    sparsest such observation instead, so every validation track is queried.
    """
    obs = observations.reset_index(drop=True).assign(row=lambda f: np.arange(len(f)))
    obs = obs[(obs["session"] == session) & obs["track_id"].isin(tracks)].sort_values(["track_id", "obs_id"])
    rng = np.random.default_rng([seed, SPLIT_STREAM, 1])
    db_rows, db_labels, q_rows, q_labels = [], [], [], []
    for track, group in obs.groupby("track_id", sort=True):
        entry = group.iloc[int(rng.integers(len(group)))]
        others = group[group["utime"] != entry["utime"]]
        if others.empty:
            continue
        spl = others[others["n_points"] < spl_max_points]
        if len(spl):
            chosen = spl.iloc[rng.permutation(len(spl))[:max_queries]]
        else:
            chosen = others.sort_values(["n_points", "obs_id"], kind="stable").iloc[:1]
        db_rows.append(int(entry["row"]))
        db_labels.append(int(track))
        q_rows += chosen["row"].tolist()
        q_labels += [int(track)] * len(chosen)
    return ValidationSet(*(np.asarray(v, dtype=np.int64) for v in (db_rows, db_labels, q_rows, q_labels)))
