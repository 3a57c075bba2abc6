"""05_train: the loss against its formula, the ring convolution, overfitting, resuming, the stage."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest
import torch
import torch.nn.functional as F
from hypothesis import given, settings
from hypothesis import strategies as st
from torch import nn

from spl import stages
from spl.config import TrainConfig, load_config
from spl.descriptors.raw import raw_embeddings
from spl.encoders.checkpoint import load_encoder
from spl.encoders.embedding import MIN_PASS, embed, embed_batch, passes
from spl.encoders.model import (
    PoleEncoder,
    RingConv,
    images_to_tensor,
    max_pool_2x2,
    ring_max_pool_3x3,
    ring_pad,
    uint8_tensor,
)
from spl.errors import ConfigError
from spl.runs import catalog
from spl.runs.artifacts import Run
from spl.runs.atomic import write_parquet
from spl.runs.pipeline import run_stage
from spl.stages.train.augment import augment
from spl.stages.train.loop import recalibrate_batchnorm, replay, train_encoder
from spl.stages.train.losses import nt_xent, supcon
from spl.stages.train.objectives import SupervisedObjective
from spl.stages.train.sampler import epoch_batches, training_set
from spl.stages.train.split import split_tracks, validation_set


def nt_xent_numpy(z1: np.ndarray, z2: np.ndarray, tau: float) -> float:
    """The formula written out: mean over 2B anchors of -log softmax at the partner."""
    z = np.concatenate([z1, z2])
    n, total = len(z1), 0.0
    for i in range(2 * n):
        partner = (i + n) % (2 * n)
        logits = np.array([z[i] @ z[k] / tau for k in range(2 * n) if k != i])
        others = [k for k in range(2 * n) if k != i]
        total += -(z[i] @ z[partner] / tau) + np.log(np.sum(np.exp(logits)))
        assert partner in others
    return total / (2 * n)


def test_nt_xent_matches_the_formula():
    rng = np.random.default_rng(0)
    z1 = rng.normal(size=(5, 8))
    z2 = rng.normal(size=(5, 8))
    z1 /= np.linalg.norm(z1, axis=1, keepdims=True)
    z2 /= np.linalg.norm(z2, axis=1, keepdims=True)
    for tau in (0.07, 0.5):
        got = nt_xent(torch.tensor(z1), torch.tensor(z2), tau).item()
        assert got == pytest.approx(nt_xent_numpy(z1, z2, tau), rel=1e-9)


def supcon_numpy(z: np.ndarray, labels: np.ndarray, tau: float) -> float:
    """Khosla et al.'s L_out written out: for each anchor with a positive, the mean over its
    positives p of -log(exp(z_i.z_p / tau) / sum over every a != i of exp(z_i.z_a / tau))."""
    losses = []
    for i in range(len(z)):
        others = [a for a in range(len(z)) if a != i]
        positives = [p for p in others if labels[p] == labels[i]]
        if not positives:
            continue
        denominator = np.sum([np.exp(z[i] @ z[a] / tau) for a in others])
        losses.append(np.mean([-np.log(np.exp(z[i] @ z[p] / tau) / denominator) for p in positives]))
    return float(np.mean(losses))


def _unit(rng, shape):
    z = rng.normal(size=shape)
    return z / np.linalg.norm(z, axis=1, keepdims=True)


def test_supcon_with_two_views_per_track_is_nt_xent():
    rng = np.random.default_rng(3)
    z1, z2 = _unit(rng, (6, 8)), _unit(rng, (6, 8))
    labels = torch.cat([torch.arange(6), torch.arange(6)])
    for tau in (0.07, 0.5):
        got = supcon(torch.tensor(np.concatenate([z1, z2])), labels, tau).item()
        assert got == pytest.approx(nt_xent(torch.tensor(z1), torch.tensor(z2), tau).item(), rel=1e-12)


def test_supcon_matches_the_papers_formula_with_four_views_per_track():
    rng = np.random.default_rng(4)
    labels = np.repeat([[0, 1, 2]], 4, axis=0).ravel()  # views 1..4 of tracks 0, 1, 2 in turn
    labels[-1] = 7  # an anchor without a positive is left out
    z = _unit(rng, (12, 5))
    for tau in (0.07, 0.3):
        got = supcon(torch.tensor(z), torch.tensor(labels), tau).item()
        assert got == pytest.approx(supcon_numpy(z, labels, tau), rel=1e-9)


def test_an_epoch_of_four_views_has_distinct_views_where_a_track_has_them():
    _, obs = synthetic_tracks(n_tracks=7, per_track=5)
    obs = obs[~((obs["track_id"] == 10) & (obs["utime"] >= 2000))]  # track 10: two observations only
    ts = training_set(obs, "train", 2)
    batches = epoch_batches(ts, 3, np.random.default_rng(2), views=4)
    assert [len(b) for b in batches] == [12, 12]
    for b in batches:
        views = b.reshape(4, 3)  # row v: view v of the batch's three tracks
        assert (ts.labels[views] == ts.labels[views[0]]).all()
        for column in views.T:
            rows = ts.rows[column]
            size = ts.starts[ts.labels[column[0]] + 1] - ts.starts[ts.labels[column[0]]]
            assert len(set(rows)) == min(4, size)


def test_ring_convolution_is_periodic_in_theta():
    torch.manual_seed(0)
    conv = RingConv(1, 4, 3)
    x = torch.rand(2, 1, 8, 36)
    for k in (1, 5, 35):
        assert torch.allclose(conv(torch.roll(x, k, dims=3)), torch.roll(conv(x), k, dims=3), atol=1e-6)


@settings(max_examples=30, deadline=None)
@given(
    channels=st.integers(1, 4),
    cols=st.integers(1, 9),
    pad=st.integers(0, 2),
    channels_last=st.booleans(),
    seed=st.integers(0, 2**16),
)
def test_ring_pad_is_the_circular_pad_in_the_inputs_layout(channels, cols, pad, channels_last, seed):
    x = torch.randn(2, channels, 3, max(cols, pad), generator=torch.Generator().manual_seed(seed))
    if channels_last:
        x = x.contiguous(memory_format=torch.channels_last)
    padded = ring_pad(x, pad)
    assert torch.equal(padded, F.pad(x, (pad, pad, 0, 0), mode="circular"))
    layout = torch.channels_last if channels_last else torch.contiguous_format
    assert padded.is_contiguous(memory_format=layout)


def test_every_convolution_of_the_encoder_reads_channels_last_forward_and_backward():
    # oneDNN converts an NCHW input (and its gradient) to NHWC and back around every convolution:
    # the layout is the encoder's speed (spl/encoders/model.py), so a stray NCHW step fails here
    from torch.utils._python_dispatch import TorchDispatchMode

    class Layouts(TorchDispatchMode):
        def __init__(self):
            super().__init__()
            self.seen = []

        def __torch_dispatch__(self, func, types, args=(), kwargs=None):
            if func.overloadpacket in (torch.ops.aten.convolution, torch.ops.aten.convolution_backward):
                tensors = [a for a in args[:3] if isinstance(a, torch.Tensor) and a.dim() == 4]
                self.seen.append(
                    (
                        func.overloadpacket.__name__,
                        [t.is_contiguous(memory_format=torch.channels_last) for t in tensors],
                    )
                )
            return func(*args, **(kwargs or {}))

    encoder = PoleEncoder()
    x = images_to_tensor(np.random.default_rng(0).integers(0, 256, (4, 80, 360), dtype=np.uint8))
    convolutions = sum(isinstance(m, nn.Conv2d) for m in encoder.modules())
    with Layouts() as layouts:
        encoder.train()(x).sum().backward()
        with torch.no_grad():
            encoder.eval()(x)
    names = [name for name, _ in layouts.seen]
    assert names.count("convolution") == 2 * convolutions and names.count("convolution_backward") == convolutions
    assert all(all(flags) for _, flags in layouts.seen), layouts.seen


def test_encoder_gives_unit_norm_128d_embeddings():
    encoder = PoleEncoder().eval()
    with torch.no_grad():
        z = encoder(images_to_tensor(np.random.default_rng(0).integers(0, 256, (3, 80, 360), dtype=np.uint8)))
    assert z.shape == (3, 128)
    assert torch.allclose(z.norm(dim=1), torch.ones(3), atol=1e-6)


@settings(max_examples=40, deadline=None)
@given(
    rows=st.integers(1, 9),
    cols=st.integers(2, 12),
    odd_rows=st.booleans(),
    odd_cols=st.booleans(),
    occupied=st.floats(0.05, 0.95),
    seed=st.integers(0, 2**16),
)
def test_the_fast_pools_are_max_pool2d_value_for_value_and_gradient_for_gradient(
    rows, cols, odd_rows, odd_cols, occupied, seed
):
    # the encoder's pools, against the calls they replace: the same maxima (odd sizes floored, or
    # wrapped at the ring's seam), and the same element of each window chosen, ties included (ReLU
    # zeros tie in most windows); the ring pool with a gradient (training) and without (inference)
    g = torch.Generator().manual_seed(seed)
    x = torch.where(
        torch.rand(3, 1, 2 * rows + 1, 2 * cols, generator=g) < occupied,
        torch.rand(3, 1, 2 * rows + 1, 2 * cols, generator=g),
        0.0,
    )
    assert torch.equal(max_pool_2x2(x), F.max_pool2d(x, 2))
    y = torch.relu(torch.randn(2, 5, 2 * rows + odd_rows, 2 * cols + 2 + odd_cols, generator=g))
    y.masked_fill_(torch.rand(y.shape, generator=g) > occupied, 0.0)
    a, b = y.clone().requires_grad_(), y.clone().requires_grad_()
    fast = ring_max_pool_3x3(a)
    reference = F.max_pool2d(F.pad(b, (1, 1, 0, 0), mode="circular"), 3, stride=2, padding=(1, 0))
    assert torch.equal(fast, reference) and fast.is_contiguous(memory_format=torch.channels_last)
    with torch.no_grad():
        assert torch.equal(ring_max_pool_3x3(y), reference)
    upstream = torch.randn(reference.shape, generator=g)
    fast.backward(upstream)
    reference.backward(upstream)
    assert torch.equal(a.grad, b.grad)


def test_the_inference_pools_keep_max_pool2ds_nan_and_infinities():
    x = torch.zeros(1, 2, 6, 8)
    x[0, 0, 2, 3], x[0, 1, 0, 7], x[0, 1, 5, 0] = torch.nan, -torch.inf, torch.inf
    with torch.no_grad():
        for fast, reference in (
            (max_pool_2x2(x), F.max_pool2d(x, 2)),
            (ring_max_pool_3x3(x), F.max_pool2d(F.pad(x, (1, 1, 0, 0), mode="circular"), 3, 2, (1, 0))),
        ):
            assert torch.equal(fast.isnan(), reference.isnan()) and fast.isnan().any()
            assert torch.equal(torch.nan_to_num(fast), torch.nan_to_num(reference))


def test_augmenting_the_uint8_images_gives_the_values_of_augmenting_their_floats():
    images = np.random.default_rng(3).integers(0, 256, (6, 80, 360), dtype=np.uint8)
    images[images < 230] = 0
    as_uint8 = images_to_tensor(augment(uint8_tensor(images), 3, 0.1, torch.Generator().manual_seed(5)))
    as_float = augment(images_to_tensor(images), 3, 0.1, torch.Generator().manual_seed(5))
    assert torch.equal(as_uint8, as_float)
    assert not torch.equal(as_uint8, images_to_tensor(images))  # it did augment


def test_embeddings_are_the_same_bytes_whatever_the_inference_batch(tmp_path):
    # train.eval_batch says how many images a pass takes, not what comes out (checkpoint.HOW_NOT_WHAT),
    # at the default one thread and batches of 7 or more (one image alone differs in its last bits)
    torch.manual_seed(0)
    encoder = PoleEncoder()
    recalibrate = np.random.default_rng(1).integers(0, 256, (300, 80, 360), dtype=np.uint8)
    recalibrate[recalibrate < 240] = 0
    recalibrate_batchnorm(encoder, recalibrate, np.arange(300))  # statistics unlike the initial ones
    images = recalibrate[::-1].copy()
    written, previous = {}, torch.get_num_threads()
    torch.set_num_threads(TrainConfig().threads)
    try:
        for batch in (7, 64, 256):
            embed(encoder, images, tmp_path / f"{batch}.npy", batch=batch)
            written[batch] = (tmp_path / f"{batch}.npy").read_bytes()
    finally:
        torch.set_num_threads(previous)
    assert written[7] == written[64] == written[256]


def test_a_few_images_embedded_alone_are_the_bytes_of_the_same_images_among_many():
    # unpadded, one image alone gives other last bits on this machine's oneDNN kernels (measured)
    torch.manual_seed(0)
    encoder = PoleEncoder()
    images = np.random.default_rng(2).integers(0, 256, (64, 80, 360), dtype=np.uint8)
    images[images < 240] = 0
    previous = torch.get_num_threads()
    torch.set_num_threads(TrainConfig().threads)
    try:
        among_many = embed_batch(encoder, images)
        alone = [embed_batch(encoder, images[:n]) for n in range(1, MIN_PASS + 1)]
    finally:
        torch.set_num_threads(previous)
    for n, few in enumerate(alone, start=1):
        assert few.tobytes() == among_many[:n].tobytes(), n
    assert embed_batch(encoder, images[:0]).shape == (0, 128)


@given(n=st.integers(0, 600), batch=st.integers(1, 300))
def test_inference_passes_cover_every_image_once_and_none_is_short(n, batch):
    parts = passes(n, batch)
    assert [i for part in parts for i in range(part.start, part.stop)] == list(range(n))
    assert all(len(range(n)[part]) <= max(batch, MIN_PASS) + MIN_PASS - 1 for part in parts)
    assert all(len(range(n)[part]) >= min(MIN_PASS, n) for part in parts)


def synthetic_tracks(n_tracks=6, per_track=4, seed=0):
    """Each track: a fixed random pattern of occupied pixels; its views lose and gain a few."""
    rng = np.random.default_rng(seed)
    images = np.zeros((n_tracks * per_track, 80, 360), np.uint8)
    rows = []
    for t in range(n_tracks):
        pattern = rng.random((80, 360)) < 0.03
        for v in range(per_track):
            view = pattern & (rng.random((80, 360)) > 0.2)
            images[t * per_track + v] = np.where(view, 200, 0)
            rows.append({"session": "train", "utime": 1000 * v + t, "track_id": 10 + t})
    obs = pd.DataFrame(rows)
    obs.insert(0, "obs_id", np.arange(len(obs)))
    return images, obs


FAST = dict(
    epochs=40,
    batch_tracks=6,
    widths=[8, 8, 16, 16],
    embedding_dim=16,
    augment_shift_deg=0,
    augment_dropout=0.0,
    threads=1,
    device="cpu",  # the bytes compared here are the CPU's; the CUDA path has its own test
)


def test_epoch_visits_every_track_once_with_two_distinct_views():
    _, obs = synthetic_tracks(n_tracks=7)
    ts = training_set(obs, "train", 2)
    batches = epoch_batches(ts, 3, np.random.default_rng(1))
    assert [len(b) for b in batches] == [6, 6]  # 7 tracks: 3 + 3, the lone last one dropped
    for b in batches:
        n = len(b) // 2
        assert (ts.labels[b[:n]] == ts.labels[b[n:]]).all()
        assert (ts.rows[b[:n]] != ts.rows[b[n:]]).all()
        assert len(set(ts.labels[b[:n]])) == n


@pytest.mark.parametrize(
    ("method", "head"), [("sl", "cosine"), ("sl", "linear"), ("sl", "learnable"), ("cl", ""), ("supcon", "")]
)
def test_each_objective_overfits_a_handful_of_tracks(tmp_path, method, head):
    images, obs = synthetic_tracks()
    ts = training_set(obs, "train", 2)
    cfg = TrainConfig(**FAST, **({"sl_head": head} if head else {}))
    history = train_encoder(method, images, ts, cfg, seed=0, out_dir=tmp_path)
    assert history["loss"].iloc[-5:].mean() < history["loss"].iloc[:5].mean()  # the loss decreases
    encoder = load_encoder(tmp_path / "model.pt")
    embed(encoder, images, tmp_path / "e.npy")
    z = np.load(tmp_path / "e.npy")
    labels = ts.labels[np.argsort(ts.rows)]
    if method == "sl":  # top-1 of the classifier on its own training images
        state = torch.load(tmp_path / "model.pt", weights_only=False)
        head = SupervisedObjective(cfg.embedding_dim, ts.n_classes, cfg.sl_head, cfg.sl_scale)
        head.load_state_dict(state["objective"])
        with torch.no_grad():
            predicted = head.logits(torch.as_tensor(z)).argmax(1).numpy()
        assert (predicted == labels).mean() == 1.0
    else:  # top-1 retrieval among its own training images
        sim = z @ z.T
        np.fill_diagonal(sim, -np.inf)
        assert (labels[sim.argmax(1)] == labels).mean() == 1.0


def test_resumed_training_equals_uninterrupted(tmp_path):
    images, obs = synthetic_tracks()
    ts = training_set(obs, "train", 2)
    cfg = TrainConfig(**{**FAST, "epochs": 4})
    train_encoder("cl", images, ts, cfg, seed=3, out_dir=tmp_path / "straight")
    train_encoder("cl", images, ts, cfg, seed=3, out_dir=tmp_path / "resumed", stop_after=2)
    history = train_encoder("cl", images, ts, cfg, seed=3, out_dir=tmp_path / "resumed")
    assert history["epoch"].tolist() == [1, 2, 3, 4]
    a = torch.load(tmp_path / "straight" / "model.pt", weights_only=False)["encoder"]
    b = torch.load(tmp_path / "resumed" / "model.pt", weights_only=False)["encoder"]
    assert all(torch.equal(a[k], b[k]) for k in a)


def test_raw_baseline_is_the_normalised_flat_image():
    images, _ = synthetic_tracks(n_tracks=2, per_track=2)
    z = raw_embeddings(images, np.array([3, 0]))
    flat = images[3].astype(np.float32).ravel()
    np.testing.assert_allclose(z[0], flat / np.linalg.norm(flat), rtol=1e-6)
    assert z.shape == (2, 80 * 360)


def test_stage_trains_only_on_the_training_session(tmp_path):
    images, obs = synthetic_tracks(n_tracks=4, per_track=3)
    test_images, test_obs = synthetic_tracks(n_tracks=2, per_track=3, seed=5)
    test_obs = test_obs.assign(session="test", obs_id=test_obs["obs_id"] + len(obs))
    cfg = _two_epoch_stage_config(tmp_path)
    run = _run_with_inputs(cfg, pd.concat([obs, test_obs], ignore_index=True), np.concatenate([images, test_images]))
    result = run_stage(stages.TRAIN, run, progress=False, figures=False)
    assert result.counts["training_tracks"] == 4
    for method in ("sl", "cl", "random"):
        z = catalog.embeddings(run, method)
        assert z.shape == (18, 16)
        np.testing.assert_allclose(np.linalg.norm(z, axis=1), 1.0, atol=1e-5)
        history = catalog.history(run, method)
        assert len(history) == (1 if method == "random" else 2)  # random: its one (untrained) state
    assert run.path(stages.TRAIN, "raw/method.json").exists()
    assert run_stage(stages.TRAIN, run, progress=False, figures=False).reused


def _two_epoch_stage_config(root, extra: dict | None = None):
    """The quick profile with sessions train/test, the FAST encoder, two epochs, no held-out tracks."""
    return load_config(
        "quick",
        overrides={
            "output_root": str(root),
            "data.sessions": ["train", "test"],
            **{f"train.{k}": v for k, v in FAST.items()},
            "train.epochs": 2,
            "train.batch_tracks": 4,
            "train.validation_share": 0.0,
            "train.unseen_share": 0.0,
            "train.patience": 0,
            **(extra or {}),
        },
    )


def _run_with_inputs(cfg, obs: pd.DataFrame, images: np.ndarray) -> Run:
    run = Run.create(cfg)
    run.stage_dir(stages.TRACK)
    write_parquet(run.path(stages.TRACK, "observations.parquet"), obs)
    run.stage_dir(stages.POLE_IMAGE)
    np.save(run.path(stages.POLE_IMAGE, "images.npy"), images)
    return run


def test_validation_and_unseen_tracks_never_reach_training_or_each_other():
    images, obs = synthetic_tracks(n_tracks=20, per_track=4)
    obs["n_points"] = np.arange(len(obs)) % 15
    split = split_tracks(obs, "train", 2, 0.15, 0.15, seed=0)
    role = dict(zip(split.track_id, split.role))
    assert sorted(split.role.value_counts().items()) == [("train", 14), ("unseen", 3), ("validation", 3)]
    held = {t for t, r in role.items() if r != "train"}
    train = [t for t, r in role.items() if r == "train"]
    ts = training_set(obs, "train", 2, np.array(train))
    assert held.isdisjoint(ts.track_ids)
    for batch in epoch_batches(ts, 4, np.random.default_rng(0)):
        assert held.isdisjoint(obs["track_id"].to_numpy()[ts.rows[batch]])
    vs = validation_set(obs, "train", [t for t, r in role.items() if r == "validation"], 10, 5, seed=0)
    used = obs["track_id"].to_numpy()[np.concatenate([vs.db_rows, vs.query_rows])]
    assert {role[t] for t in used} == {"validation"}  # no unseen (and no training) track is validated on
    assert len(vs) == 3 and (vs.db_labels == np.sort(vs.db_labels)).all()
    db_scan = dict(zip(vs.db_labels, obs["utime"].to_numpy()[vs.db_rows]))
    assert all(obs["utime"].to_numpy()[r] != db_scan[t] for r, t in zip(vs.query_rows, vs.query_labels))
    again = split_tracks(obs.sample(frac=1.0, random_state=3), "train", 2, 0.15, 0.15, seed=0)
    pd.testing.assert_frame_equal(again, split)  # the split depends on the seed, not on row order


def test_early_stopping_returns_the_best_epoch_of_a_synthetic_history():
    history = {1: 10.0, 2: 12.0, 3: 11.0, 4: 12.0, 5: 9.0, 6: 8.0, 7: 30.0}
    assert replay(history, patience=2, epochs=10) == (2, 4)  # a tie is no improvement: stops at 4
    assert replay(history, patience=5, epochs=10) == (7, 10)
    assert replay(history, patience=0, epochs=10) == (7, 10)  # no early stopping: the whole budget
    assert replay({2: 5.0, 4: 6.0, 6: 4.0}, patience=2, epochs=10) == (4, 6)  # validated every 2nd epoch


def test_early_stopping_keeps_the_best_checkpoint(tmp_path):
    images, obs = synthetic_tracks(n_tracks=12, per_track=4)
    obs["n_points"] = 5
    split = split_tracks(obs, "train", 2, 0.25, 0.0, seed=0)
    train = split.track_id[split.role == "train"].to_numpy()
    ts = training_set(obs, "train", 2, train)
    vs = validation_set(obs, "train", split.track_id[split.role == "validation"].to_numpy(), 10, 3, seed=0)
    cfg = TrainConfig(**{**FAST, "epochs": 12, "patience": 3, "validate_every": 1})
    history = train_encoder("cl", images, ts, cfg, seed=1, out_dir=tmp_path, validation=vs)
    scored = history[history.val_r1.notna()]
    assert len(scored) == len(history)  # validated every epoch
    chosen, last = replay(dict(zip(scored.epoch, scored.val_r1)), 3, 12)
    assert history.epoch.max() == last and history.loc[history.chosen, "epoch"].tolist() == [chosen]
    state = torch.load(tmp_path / "model.pt", weights_only=False)
    assert state["epoch"] == chosen and not (tmp_path / "last.pt").exists()


def test_two_training_seeds_give_different_encoders_and_both_are_evaluated(tmp_path):
    images, obs = synthetic_tracks(n_tracks=8, per_track=3)
    test_images, test_obs = synthetic_tracks(n_tracks=8, per_track=3)  # the same patterns: the same poles
    test_obs = test_obs.assign(session="test", obs_id=test_obs["obs_id"] + len(obs), track_id=test_obs.track_id + 100)
    both = pd.concat([obs, test_obs], ignore_index=True)
    both["landmark_id"] = both["track_id"] % 100
    both["x"], both["y"], both["range"] = 0.0, 0.0, 12.0
    both["n_points"], both["is_spl"] = 5, True
    cfg = load_config(
        "quick",
        overrides={
            "output_root": str(tmp_path),
            "data.sessions": ["train", "test"],
            **{f"train.{k}": v for k, v in FAST.items()},
            "train.epochs": 2,
            "train.batch_tracks": 4,
            "train.seeds": 2,
            "train.methods": ["cl", "raw"],
            "train.validation_share": 0.25,
            "train.unseen_share": 0.0,
            "evaluate.n_seeds": 2,
            "evaluate.bootstrap": 50,
            "evaluate.baselines": ["fourier", "ringkey"],  # no scans here for fpfh (tested in test_baselines)
        },
    )
    run = _run_with_inputs(cfg, both, np.concatenate([images, test_images]))
    write_parquet(
        run.path(stages.TRACK, "landmarks.parquet"),
        pd.DataFrame(
            {
                "landmark_id": np.arange(8),
                "x": 0.0,
                "y": 0.0,
                "train_track_id": 10 + np.arange(8),
                "test_track_id": 110 + np.arange(8),
            }
        ),
    )
    run_stage(stages.TRAIN, run, progress=False, figures=False)
    a, b = (torch.load(run.path(stages.TRAIN, f"cl/seed{k}/model.pt"), weights_only=False) for k in (0, 1))
    assert (a["seed"], b["seed"]) == (0, 1)
    assert any(not torch.equal(a["encoder"][k], b["encoder"][k]) for k in a["encoder"])
    run_stage(stages.EVALUATE, run, progress=False, figures=False)
    ranks = catalog.ranks(run)
    assert sorted(ranks.loc[ranks.method == "cl", "train_seed"].unique()) == [0, 1]
    assert ranks.loc[ranks.method == "raw", "train_seed"].unique().tolist() == [-1]
    overall = catalog.recall_tables(run)["recall_overall"].set_index(["method", "landmarks"])
    assert overall.loc[("cl", "all"), "train_seeds"] == 2 and overall.loc[("raw", "all"), "train_seeds"] == 1


def test_sl_heads_scale_the_cosine_or_learn_the_scale():
    z = torch.nn.functional.normalize(torch.randn(6, 16), dim=1)
    labels = torch.arange(6) % 3
    cosine = SupervisedObjective(16, 3, "cosine", 14.0)
    logits = cosine.logits(z)
    assert logits.abs().max() <= 14.0 + 1e-5 and not any(p is cosine.log_scale for p in cosine.parameters())
    learnable = SupervisedObjective(16, 3, "learnable", 14.0)
    assert any(p is learnable.log_scale for p in learnable.parameters())
    learnable(z, labels).loss.backward()
    assert learnable.log_scale.grad is not None
    linear = SupervisedObjective(16, 3)
    assert linear.fc.bias is not None and cosine.fc.bias is None


def test_bad_parameters_name_the_key():
    with pytest.raises(ConfigError, match="train.methods"):
        load_config("quick", overrides={"train.methods": ["sl", "svm"]})
    with pytest.raises(ConfigError, match="train.batch_tracks"):
        load_config("quick", overrides={"train.batch_tracks": 1})


def test_pooled_encoders_are_the_bytes_of_in_process_ones(tmp_path):
    """05 with its encoders in two spawned workers writes what one process writes."""
    images, obs = synthetic_tracks(n_tracks=4, per_track=3)
    outputs = {}
    for workers in (1, 2):
        cfg = _two_epoch_stage_config(tmp_path / f"w{workers}", {"workers": workers, "train.threads": 2})
        run = _run_with_inputs(cfg, obs, images)
        run_stage(stages.TRAIN, run, progress=False, figures=False)
        outputs[workers] = {m: catalog.embeddings(run, m).tobytes() for m in ("sl", "cl", "random")}
    assert outputs[1] == outputs[2]


def test_mixed_precision_is_ignored_on_the_cpu(tmp_path):
    images, obs = synthetic_tracks()
    ts = training_set(obs, "train", 2)
    states = []
    for amp in (True, False):
        cfg = TrainConfig(**{**FAST, "epochs": 2, "amp": amp, "device": "cpu"})
        train_encoder("sl", images, ts, cfg, seed=1, out_dir=tmp_path / str(amp))
        states.append(torch.load(tmp_path / str(amp) / "model.pt", weights_only=False)["encoder"])
    assert all(torch.equal(states[0][k], states[1][k]) for k in states[0])


@pytest.mark.skipif(not torch.cuda.is_available(), reason="no CUDA device here")
def test_the_cuda_path_is_chosen_and_trains_in_mixed_precision(tmp_path):
    from spl.encoders.embedding import pick_device

    assert pick_device("auto").type == "cuda"
    images, obs = synthetic_tracks()
    ts = training_set(obs, "train", 2)
    cfg = TrainConfig(**{**FAST, "epochs": 20, "device": "auto"})
    history = train_encoder("cl", images, ts, cfg, seed=0, out_dir=tmp_path)
    assert np.isfinite(history["loss"]).all() and history["loss"].iloc[-3:].mean() < history["loss"].iloc[:3].mean()
    encoder = load_encoder(tmp_path / "model.pt", "cuda")
    assert next(encoder.parameters()).is_cuda
    embed(encoder, images, tmp_path / "e.npy")
    z = np.load(tmp_path / "e.npy")
    np.testing.assert_allclose(np.linalg.norm(z, axis=1), 1.0, atol=1e-3)


def test_auto_picks_cuda_when_torch_sees_a_device(monkeypatch):
    from spl.encoders.embedding import pick_device

    monkeypatch.setattr(torch.cuda, "is_available", lambda: True)
    assert pick_device("auto").type == "cuda"
    assert pick_device("cpu").type == "cpu"
    monkeypatch.setattr(torch.cuda, "is_available", lambda: False)
    assert pick_device("auto").type == "cpu"


def test_every_objective_is_one_class_named_as_its_method_and_known_everywhere_a_method_is():
    from spl.config import METHODS, TrainConfig
    from spl.descriptors.registry import RESERVED
    from spl.stages.figures import METHOD_STYLE
    from spl.stages.train.objectives import OBJECTIVES, TRAINED, build_objective

    assert TRAINED == ("sl", "cl", "supcon")  # the order the methods train in
    cfg = TrainConfig()
    for name, cls in OBJECTIVES.items():
        assert cls.method == name
        assert name in METHODS  # train.methods accepts it
        assert name in RESERVED  # no user descriptor may take its name
        assert name in METHOD_STYLE  # every figure draws it in one colour
        objective = build_objective(name, cfg, n_classes=7)
        assert type(objective) is cls and objective.views >= 2
    with pytest.raises(ValueError, match="no training objective for method 'random'"):
        build_objective("random", cfg, n_classes=7)
