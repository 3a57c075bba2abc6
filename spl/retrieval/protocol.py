"""The retrieval protocol of the paper, and its statistics.

Database: for each landmark (a training-session track matched in at least one test session),
one observation of its training-session track, drawn at random. Queries, for each test session
on its own: for each landmark matched there, one SPL observation (is_spl) of its track in that
session, drawn at random; a landmark without one has no query there. Every test session is
ranked against the same database draw, so sessions differ by their queries alone. Retrieval by
cosine similarity; Recall@K is the share of queries whose landmark is among the K most
similar database entries. Ties are broken against the query (an entry scoring the same as
the correct one ranks before it), so an empty image, equally similar to everything, counts
as a miss rather than a lucky hit. Similarities are computed in float64 and compared at
`SIMILARITY_DECIMALS`: entries equal in exact arithmetic (identical images, identical columns,
empty bins) then tie on every machine, whatever order BLAS summed them in.
"""

from __future__ import annotations

import numpy as np
import pandas as pd

DRAW_COLUMNS = ["obs_id", "row", "landmark_id", "range", "n_points", "seed"]

#: Similarities are rounded to this many decimals before ranking. Summation order moves a float64
#: similarity by at most ~2e-14 (`spl doctor`: ringkey's complex product at 1 to 8 BLAS threads),
#: five orders below 1e-9; no two entries that differ by a meaningful amount are within it.
SIMILARITY_DECIMALS = 9


def draw(
    observations: pd.DataFrame, train_session: str, test_sessions: list[str], seed: int, database_size: int = 0
) -> tuple[pd.DataFrame, dict[str, pd.DataFrame]]:
    """(database, {test session: its SPL queries}) for one seed; `row` is the observation's row
    (= its image/embedding).

    The database and the first test session's queries come from `default_rng(seed)`, test
    session k > 0 from a stream of its own, so adding a session never changes another's draw
    (and one test session is drawn exactly as the two-session study drew it).

    `database_size` N > 0 keeps N landmarks (all there are, if fewer), redrawn per draw from
    a stream of its own: the landmarks that have a query in some test session first (N of them
    at random if there are more), then others at random as distractors; every session's
    queries are those of the kept landmarks. Every query's landmark is thus in the database
    exactly once and chance Recall@1 is 1/N, as in the paper's protocol (its 359 landmarks all
    had a query).
    """
    obs = observations.reset_index(drop=True).assign(row=lambda f: np.arange(len(f)))
    common = obs[obs["landmark_id"] >= 0]
    rng = np.random.default_rng(seed)
    database = one_per_landmark(common[common["session"] == train_session], rng, seed)
    spl = common[common["is_spl"].astype(bool)]
    queries = {}
    for k, session in enumerate(test_sessions):
        stream = rng if k == 0 else np.random.default_rng([seed, SESSION_STREAM, k])
        drawn = one_per_landmark(spl[spl["session"] == session], stream, seed)
        queries[session] = drawn[drawn["landmark_id"].isin(database["landmark_id"])].reset_index(drop=True)
    if database_size:
        queried = np.unique(np.concatenate([q["landmark_id"].to_numpy(np.int64) for q in queries.values()]))
        keep = subsample_landmarks(
            queried, database["landmark_id"].to_numpy(), database_size, np.random.default_rng([seed, DATABASE_STREAM])
        )
        database = database[database["landmark_id"].isin(keep)].reset_index(drop=True)
        queries = {s: q[q["landmark_id"].isin(keep)].reset_index(drop=True) for s, q in queries.items()}
    for q in queries.values():
        check_draw(database, q)
    return database, queries


DATABASE_STREAM = 7  # the database subsample's random stream: default_rng([seed, DATABASE_STREAM])
QUERY_STREAM = 8  # query set j's random stream: default_rng([seed, QUERY_STREAM, j]) (+ [k], session k > 0)
SESSION_STREAM = 9  # test session k > 0's SPL queries: default_rng([seed, SESSION_STREAM, k])


def one_per_landmark(frame: pd.DataFrame, rng: np.random.Generator, seed: int) -> pd.DataFrame:
    """One uniformly random observation of each landmark in `frame` (DRAW_COLUMNS)."""
    if frame.empty:
        return pd.DataFrame({c: pd.Series(dtype="int64") for c in DRAW_COLUMNS}).astype({"range": float})
    frame = frame.sort_values(["landmark_id", "obs_id"], kind="stable")
    key = rng.random(len(frame))  # a uniform random pick within each landmark
    picked = frame.assign(key=key).sort_values(["landmark_id", "key"], kind="stable").drop_duplicates("landmark_id")
    return picked.assign(seed=seed)[DRAW_COLUMNS].reset_index(drop=True)


def draw_queries(
    observations: pd.DataFrame,
    test_session: str,
    database: pd.DataFrame,
    allowed: np.ndarray,
    seed: int,
    stream: int,
    session_index: int = 0,
) -> pd.DataFrame:
    """Queries of one query set against a drawn database: one random observation of `test_session`
    (the `session_index`-th test session) of each database landmark among the `allowed` ones (a
    mask over observations' rows)."""
    obs = observations.reset_index(drop=True).assign(row=lambda f: np.arange(len(f)))
    pool = obs[allowed & (obs["landmark_id"] >= 0).to_numpy() & (obs["session"] == test_session).to_numpy()]
    pool = pool[pool["landmark_id"].isin(database["landmark_id"])]
    key = [seed, QUERY_STREAM, stream] + ([session_index] if session_index else [])  # session 0: as before
    queries = one_per_landmark(pool, np.random.default_rng(key), seed)
    check_draw(database, queries)
    return queries


def subsample_landmarks(queried: np.ndarray, available: np.ndarray, size: int, rng: np.random.Generator) -> np.ndarray:
    """`size` landmarks of `available`: queried ones first (a random `size` of them if more), then others."""
    queried = np.sort(queried)
    if size <= len(queried):
        return rng.choice(queried, size, replace=False)
    others = np.setdiff1d(available, queried)
    extra = rng.choice(others, min(size - len(queried), len(others)), replace=False)
    return np.concatenate([queried, extra])


def check_draw(database: pd.DataFrame, queries: pd.DataFrame) -> None:
    """The protocol's invariants; a violation is a bug, never data."""
    if database["landmark_id"].duplicated().any():
        raise AssertionError("a landmark has more than one database entry")
    if queries["landmark_id"].duplicated().any():
        raise AssertionError("a landmark has more than one query")
    if set(database["obs_id"]) & set(queries["obs_id"]):
        raise AssertionError("an observation is both a database entry and a query")
    if not set(queries["landmark_id"]) <= set(database["landmark_id"]):
        raise AssertionError("a query's landmark is not in the database")


def similarities(query_emb: np.ndarray, db_emb: np.ndarray, similarity=None) -> np.ndarray:
    """(Q, D) float64 similarities rounded to `SIMILARITY_DECIMALS`, what every ranking compares.

    `similarity(query, database)` compares descriptors; None: the cosine of unit vectors, in float64
    (a float32 product's rounding, ~1e-7, blurs ties and differs between BLAS kernels)."""
    if similarity is None:
        sim = np.asarray(query_emb, dtype=np.float64) @ np.asarray(db_emb, dtype=np.float64).T
    else:
        sim = np.asarray(similarity(query_emb, db_emb), dtype=np.float64)
    return np.round(sim, SIMILARITY_DECIMALS)


def correct_ranks(
    query_emb: np.ndarray,
    db_emb: np.ndarray,
    query_landmark: np.ndarray,
    db_landmark: np.ndarray,
    similarity=None,
) -> np.ndarray:
    """0-based rank of each query's own landmark among the database entries (ties pessimistic).

    `similarity(query, database) -> (Q, D)` compares descriptors; None: the cosine of unit vectors."""
    sim = similarities(query_emb, db_emb, similarity)
    column = {lm: j for j, lm in enumerate(db_landmark)}
    correct = np.array([column[lm] for lm in query_landmark], dtype=np.int64)
    correct_sim = sim[np.arange(len(sim)), correct]
    # Entries at least as similar as the correct one, other than itself, rank before it.
    return (sim >= correct_sim[:, None]).sum(axis=1) - 1


def recall_at(ranks: np.ndarray, ks) -> np.ndarray:
    """Recall@K (in %) for each K."""
    ks = np.asarray(ks)
    if len(ranks) == 0:
        return np.full(len(ks), np.nan)
    return (ranks[:, None] < ks[None, :]).mean(axis=0) * 100.0


def range_bin_labels(edges) -> list[str]:
    edges = list(edges)
    labels = [f"<= {edges[0]:g} m"]
    labels += [f"({a:g}, {b:g}] m" for a, b in zip(edges[:-1], edges[1:])]
    return labels + [f"> {edges[-1]:g} m"]


def range_bins(ranges: np.ndarray, edges) -> np.ndarray:
    """Bin label of each range: <= e0, (e0, e1], ..., > e_last."""
    labels = np.array(range_bin_labels(edges))
    return labels[np.searchsorted(np.asarray(edges), ranges, side="left")]


#: A landmark's group, from the role 05_train's split gave its training-session track.
GROUP_OF_ROLE = {
    "train": "seen",
    "unseen": "unseen",
    "validation": "validation",
    "too_few_views": "too_few_views",
    "new_area": "new_area",
    "buffer": "buffer",
}
UNSEEN_SESSION = "unseen_session"  # every landmark where the encoders trained on another session


def landmark_groups(landmarks: pd.DataFrame, split: pd.DataFrame, unseen_session: bool = False) -> dict[int, str]:
    """landmark_id -> seen | unseen | validation | too_few_views | new_area | buffer, from the role
    of its database-session track in 05's split; `unseen_session` (the split is another session's
    tracks, `train.session`): unseen_session for every landmark."""
    if unseen_session:
        return {int(lm): UNSEEN_SESSION for lm in landmarks["landmark_id"]}
    role = dict(zip(split["track_id"].to_numpy(np.int64), split["role"]))
    return {
        int(lm): GROUP_OF_ROLE[role.get(int(t), "too_few_views")]
        for lm, t in zip(landmarks["landmark_id"], landmarks["train_track_id"])
    }
