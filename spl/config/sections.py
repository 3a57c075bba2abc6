"""The study's configuration sections, one plain dataclass per stage (and one for the robot).

Each section is a leaf: it imports nothing from the code that uses it. `validate()` checks
the field types (`spl.config.checks`) and then the section's own rules, and every error
names the key (`detect.voxel must be > 0, got 0`). Defaults are the paper's settings where
the paper gives one; the comments say where a value comes from.
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field
from typing import ClassVar

from spl.config.checks import Section
from spl.errors import ConfigError

DEFAULT_SESSIONS = ["2012-05-26", "2012-08-04"]  # the paper's train and test sessions
ENCODINGS = ("max_height", "iris", "count")
THETA_REFS = ("world", "sensor")
GROUND_MODES = ("track", "scan", "sensor")
METHODS = ("sl", "cl", "supcon", "random", "raw")
#: The study's question, CL - SL: every paired table's first pair (method_a, method_b), the
#: headline's difference, the comparison the figures draw intervals for.
HEADLINE_PAIR = ("cl", "sl")
BASELINES = ("fourier", "ringkey", "fpfh")  # hand-made descriptors (spl/descriptors/), scored beside METHODS
SL_HEADS = ("linear", "cosine", "learnable")
QUERY_SETS = ("spl", "all", "bands")


@dataclass
class DataConfig(Section):
    """Where the sessions come from."""

    NAME: ClassVar[str] = "data"

    source: str = "twin"  # "twin": sessions written by `spl synth`; "nclt": NCLT download
    root: str = ""  # folder holding <date>/velodyne_sync; "" = data/twin/<profile> for the twin
    #: the training (database) session and one or more test (query) sessions, in the order
    #: every table lists them
    sessions: list[str] = field(default_factory=lambda: list(DEFAULT_SESSIONS))
    train_session: str = ""  # which of `sessions` trains and builds the database; "" = the first


@dataclass
class DecodeConfig(Section):
    """01_decode: which scans to use and what to do with unreadable ones."""

    NAME: ClassVar[str] = "decode"

    scan_stride: int = 1  # keep every n-th scan of a session
    max_scans: int = 0  # per session after the stride; 0 = all
    on_bad_scan: str = "skip"  # "skip": count it in the manifest and go on; "raise": stop

    def check(self) -> None:
        if self.scan_stride < 1:
            self.fail("scan_stride", ">= 1")
        if self.max_scans < 0:
            self.fail("max_scans", ">= 0 (0 = all)")
        if self.on_bad_scan not in ("skip", "raise"):
            self.fail("on_bad_scan", "'skip' or 'raise'")


@dataclass
class RobotConfig(Section):
    """Facts about the robot that several stages rely on (one place, not one per stage)."""

    NAME: ClassVar[str] = "robot"
    min_return_range: float = 2.5  # returns closer to their sensor (m) are the robot itself (02, 03, 04)

    def check(self) -> None:
        if self.min_return_range < 0:
            self.fail("min_return_range", ">= 0")


DETECT_METHODS = ("spl", "polex")
DETECT_EXTENTS = ("disc", "square")


@dataclass
class DetectConfig(Section):
    """02_detect: local maps and the pole extractor's geometry (m); see spl/extractors/extractor.py."""

    NAME: ClassVar[str] = "detect"

    method: str = "spl"  # spl: this project's extractor (below); polex: Schaefer et al. 2019 (polex_* below)
    window_m: float = 1.5  # travel accumulated into one local map (Polex: ~1.5 m)
    max_window_scans: int = 12  # a stopped robot still closes its window after this many scans
    # Where a local map reports poles (spl/geometry/extent.py): disc = within max_range of its reference
    # sensor; square = inside a square_m square centred there and turned with the robot's heading
    # (Polex's local map: 15 m along its axes, 21.2 m at its corners). 03 observes a pole only
    # where 02 could have reported it, so the same extent bounds the observations.
    extent: str = "disc"
    max_range: float = 30.0  # the disc's radius (m)
    square_m: float = 30.0  # the square's side (m)
    # polex: its NCLT configuration (acschaefer/polex, ncltpoles.py), see spl/extractors/polex.py
    polex_voxel: float = 0.2  # cubic voxels (m)
    polex_height: float = 5.0  # the map's height (m) ...
    polex_floor: float = -0.5  # ... from this far below the robot's ground-level origin
    polex_occupied: float = 0.05  # a voxel is occupied where its reflectivity exceeds this
    polex_max_width: int = 7  # pole widths 1..this many voxels
    polex_free_length: float = 0.5  # free ring about a pole (m; rounded to voxels half to even)
    polex_min_score: float = 0.6  # a layer is pole-like from this score
    polex_min_height: float = 1.0  # a pole's run of pole-like layers reaches this (m)
    polex_shift_sigma: float = 0.2  # the centre's mean shift: Gaussian of this sigma (m)
    voxel: float = 0.1  # horizontal grid of the core / free-ring test
    ground_cell: float = 0.5  # terrain height = lowest return per cell of this size
    band_low: float = 0.3  # height band (above ground) in which cores are found
    band_high: float = 2.2
    max_core_width: float = 0.8  # widest core accepted (bounding box)
    ring_gap: float = 0.1  # gap between the core's box and its free ring
    free_ring: float = 0.5  # width of the ring that must be free in the band
    max_ring_cells: int = 1  # occupied cells tolerated in the free ring
    min_run: float = 0.8  # vertical extent of returns in the band
    min_height: float = 1.95  # the core must reach this height (pedestrians do not)
    canopy_low: float = 1.6  # a cell whose lowest return is this high overhangs open ground
    canopy_high: float = 8.0  # returns above this are ignored
    canopy_inner: float = 0.6  # annulus about the core searched for overhanging returns (crowns)
    canopy_ring: float = 2.5
    canopy_sectors: int = 16  # azimuth sectors of that annulus
    max_canopy_sectors: int = 5  # more occupied sectors: a crown around a trunk, not a pole
    max_crown_cells: int = 40  # more overhanging cells: a crown (a lamp arm or head is ~10-30)
    max_canopied_share: float = 0.5  # a pole canopied in more of its local maps is a tree
    min_points: int = 3  # returns in the band
    fit_high: float = 1.5  # centre and radius from returns up to this height (below attachments)
    radius_min: float = 0.02  # radius estimates are clipped to this range
    radius_max: float = 0.5
    score_threshold: float = 0.3  # detections below this score are dropped
    map_merge_radius: float = 0.5  # merged session map: detections this close are one pole
    map_min_support: int = 2  # ... seen in at least this many local maps
    map_min_score: float = 0.4  # ... with at least this mean score
    reference_map: str = ""  # pole map to score against; "" = the twin's poles_gt.csv (or the public NCLT map)

    def check(self) -> None:
        if self.method not in DETECT_METHODS:
            self.fail("method", f"one of {', '.join(DETECT_METHODS)}")
        if self.extent not in DETECT_EXTENTS:
            self.fail("extent", f"one of {', '.join(DETECT_EXTENTS)}")
        polex_positive = ("polex_voxel", "polex_height", "polex_occupied", "polex_min_score", "polex_shift_sigma")
        for name in polex_positive + ("square_m",):
            if getattr(self, name) <= 0:
                raise ConfigError(f"detect.{name} must be > 0, got {getattr(self, name)}")
        if self.polex_occupied >= 1 or self.polex_min_score >= 1:
            raise ConfigError("detect.polex_occupied and detect.polex_min_score must be below 1")
        if self.polex_max_width < 1:
            self.fail("polex_max_width", ">= 1 voxel")
        if self.polex_free_length < self.polex_voxel / 2:
            raise ConfigError(
                f"detect.polex_free_length ({self.polex_free_length}) must be at least half a voxel "
                f"(detect.polex_voxel = {self.polex_voxel})"
            )
        if not 0 <= self.polex_min_height < self.polex_height:
            raise ConfigError(f"detect.polex_min_height must be in [0, detect.polex_height ({self.polex_height}))")
        positive = (
            "window_m",
            "voxel",
            "ground_cell",
            "free_ring",
            "max_range",
            "radius_min",
            "radius_max",
            "max_core_width",
            "canopy_ring",
        )
        for name in positive:
            if getattr(self, name) <= 0:
                raise ConfigError(f"detect.{name} must be > 0, got {getattr(self, name)}")
        if self.free_ring < self.voxel:
            raise ConfigError(
                f"detect.free_ring ({self.free_ring}) must be at least one voxel (detect.voxel = {self.voxel})"
            )
        if self.ground_cell < self.voxel:
            raise ConfigError(f"detect.ground_cell ({self.ground_cell}) must be >= detect.voxel ({self.voxel})")
        if not self.band_low < self.fit_high <= self.band_high:
            raise ConfigError(f"detect.fit_high ({self.fit_high}) must be in (detect.band_low, detect.band_high]")
        if not self.band_low < self.band_high:
            raise ConfigError(f"detect.band_low ({self.band_low}) must be below detect.band_high ({self.band_high})")
        if not self.radius_min < self.radius_max:
            raise ConfigError(
                f"detect.radius_min ({self.radius_min}) must be below detect.radius_max ({self.radius_max})"
            )
        if self.max_window_scans < 1 or self.min_points < 1 or self.max_ring_cells < 0:
            raise ConfigError("detect.max_window_scans and detect.min_points must be >= 1, detect.max_ring_cells >= 0")
        if not 0 <= self.max_canopy_sectors <= self.canopy_sectors:
            raise ConfigError(f"detect.max_canopy_sectors must be in 0..detect.canopy_sectors ({self.canopy_sectors})")
        if self.max_crown_cells < 0:
            self.fail("max_crown_cells", ">= 0")
        if not 0 < self.canopy_inner < self.canopy_ring:
            raise ConfigError("detect.canopy_inner must be in (0, detect.canopy_ring)")
        if not 0 <= self.max_canopied_share <= 1:
            self.fail("max_canopied_share", "in [0, 1]")
        if not 0 <= self.score_threshold <= 1:
            raise ConfigError("detect.score_threshold must be in [0, 1]")


@dataclass
class TrackConfig(Section):
    """Tracking, SPL observations and landmarks (training tracks matched in a test session)."""

    NAME: ClassVar[str] = "track"

    gate_base: float = 0.5  # r_gate = gate_base + gate_per_metre * range (m)
    gate_per_metre: float = 0.02
    min_hits: int = 3  # a tentative track is confirmed after this many detections
    max_misses: int = 5  # a track ends after this many local maps without a detection in range
    merge_distance: float = 0.3  # fragments of one pole closer than this are merged
    weight_min_range: float = 2.0  # position weight 1 / max(range, this)^2: centre error grows with range
    max_range: float = 30.0  # observations: poles within this range of the sensor (m) and inside detect.extent
    cut_margin: float = 0.1  # observation points: within track radius + margin of the centre
    spl_max_points: int = 10  # is_spl = n_points < spl_max_points (the paper's threshold)
    # Observations are cut from one scan per this much travel (0: every scan); tracking still
    # uses every scan. At 10 Hz consecutive views are ~0.12 m apart, near-duplicates of each other.
    view_spacing_m: float = 0.0
    match_radius: float = 1.0  # landmarks: mutual nearest train/test tracks within this (m)
    gt_radius: float = 1.0  # twin: a detection's true pole is the nearest one within this (m)

    def check(self) -> None:
        self.require(
            ("gate_base", "max_range", "match_radius", "weight_min_range", "gt_radius"), lambda v: v > 0, "> 0"
        )
        self.require(("gate_per_metre", "merge_distance", "cut_margin", "view_spacing_m"), lambda v: v >= 0, ">= 0")
        self.require(("min_hits", "max_misses", "spl_max_points"), lambda v: v >= 1, ">= 1")


@dataclass
class PoleImageConfig(Section):
    """Pole-Image: pole-centric cylindrical projection of a scan's points (Xie & Tanaka)."""

    NAME: ClassVar[str] = "image"

    radius: float = 3.0  # points within this horizontal distance of the pole centre (m)
    rows: int = 80  # radial bins, row 0 at the pole
    cols: int = 360  # azimuth bins (one degree each by default)
    encoding: str = "max_height"  # max_height | iris | count
    theta_ref: str = "world"  # world: theta from +x of W; sensor: theta = 0 towards the sensor
    z_max: float = 8.0  # heights above the pole's ground level mapped to the grey scale (m)
    ground: str = "track"  # pole's ground level: track (shared by a track's images) | scan | sensor
    ground_quantile: float = 0.25  # track: this quantile of the observations' lowest points
    below_ground: float = 0.25  # points down to this far below the ground are kept (at height 0)
    count_max: int = 32  # count: this many points in a cell (one per laser) map to 255

    def check(self) -> None:
        self.require(("radius", "z_max"), lambda v: v > 0, "> 0")
        self.require(("rows", "cols"), lambda v: v >= 1, ">= 1")
        if self.encoding not in ENCODINGS:
            self.fail("encoding", f"one of {', '.join(ENCODINGS)}")
        if self.theta_ref not in THETA_REFS:
            self.fail("theta_ref", f"one of {', '.join(THETA_REFS)}")
        if self.ground not in GROUND_MODES:
            self.fail("ground", f"one of {', '.join(GROUND_MODES)}")
        if not 0 <= self.ground_quantile <= 1:
            self.fail("ground_quantile", "in [0, 1]")
        if self.below_ground < 0:
            self.fail("below_ground", ">= 0")
        if self.count_max < 2:
            self.fail("count_max", ">= 2")


@dataclass
class TrainConfig(Section):
    """Encoders: supervised (cross-entropy over track ids) vs contrastive (NT-Xent)."""

    NAME: ClassVar[str] = "train"

    methods: list[str] = field(default_factory=lambda: ["sl", "cl", "random", "raw"])
    seeds: int = 1  # training seeds: each method is trained once per seed (seed + 0, seed + 1, ...)
    # The budget rule (one for every method), from the convergence study (CHANGELOG.md): at most
    # `epochs` epochs (an epoch visits every training track once), validated every `validate_every`,
    # stopping after `patience` epochs without a better validation Recall@1; the best epoch is kept.
    epochs: int = 120
    patience: int = 30  # 0: no early stopping
    validate_every: int = 2
    validation_share: float = 0.15  # training-session tracks held out for validation (by track, seeded)
    unseen_share: float = 0.15  # ... and held out for nothing at all (the test's unseen landmarks)
    validation_queries: int = 5  # queries per validation track (its sparsest views from other scans)
    # track: tracks drawn at random (interleaved); region: whole stretches of the route held out
    # as a new area (never trained or validated on), a buffer around them unused
    split: str = "track"
    region_share: float = 0.3  # region: share of the eligible tracks in the held-out area (at least)
    region_block_m: float = 100.0  # region: the route is cut into stretches this long, held out whole
    # region: tracks nearer a held-out one than this are used for nothing (their images could share
    # ground and neighbours with a held-out pole's); 0 = 2 x image.radius + the median pole spacing
    region_buffer_m: float = 0.0
    # the session whose tracks the encoders train and validate on: "" = the database session
    # (data.train_session); another of data.sessions makes it an unseen session for the test (no
    # database landmark is a training class), and that session is queried by nothing
    session: str = ""
    sl_head: str = "cosine"  # SL's classifier: cosine (scaled, NormFace) | learnable (scale learnt) | linear
    sl_scale: float = 14.285714285714286  # cosine / learnable (initial) logit scale s = 1 / 0.07
    batch_tracks: int = 32  # B tracks x 2 observations per batch (2B images)
    lr: float = 1e-3  # Adam
    weight_decay: float = 0.0
    temperature: float = 0.07  # NT-Xent / InfoNCE (CL and SupCon)
    supcon_views: int = 4  # SupCon: views per track in a batch (B tracks x this many; 2 = CL's NT-Xent)
    embedding_dim: int = 128
    widths: list[int] = field(default_factory=lambda: [16, 32, 64, 128])  # channels of the 4 stages
    min_track_observations: int = 2  # a training track needs this many observations (different scans)
    augment_shift_deg: int = 3  # random column roll of up to this many degrees (pose yaw noise)
    augment_dropout: float = 0.1  # share of occupied pixels randomly emptied (sparser views)
    device: str = "auto"  # auto (CUDA when available), cpu or cuda
    amp: bool = True  # on CUDA: mixed precision (float16 autocast, a loss scale); the CPU always trains in float32
    # torch CPU threads while any stage computes. A result, not only a speed: a convolution's
    # weight gradient sums in an order set by the thread count (spl doctor), so the same value
    # gives the same encoder on a 2-core and a 64-core machine; 0 = one per core (not portable).
    # One: the stages run their encoders in `workers` processes, one small network per core (the
    # paper study's two one-thread jobs ran 3.8-4.5 s per epoch each, two-thread pairs 5.3-5.9 s;
    # `benchmarks/bench_train.py --jobs 2 --against-threads 2` measures x1.03 on synthetic images)
    threads: int = 1
    # images per inference pass (validation, embeddings, 07's new images): how, not what (at one
    # thread the bytes are the same for batches of 7 or more, tested; the paper run's embeddings
    # too); 64 keeps a pass's activations in cache: x1.6 the images/s of 256 on one core
    eval_batch: int = 64

    def check(self) -> None:
        unknown = [m for m in self.methods if m not in METHODS]
        if unknown or not self.methods:
            self.fail("methods", f"a non-empty subset of {', '.join(METHODS)}")
        self.require(
            (
                "seeds",
                "epochs",
                "validate_every",
                "validation_queries",
                "batch_tracks",
                "embedding_dim",
                "eval_batch",
            ),
            lambda v: v >= 1,
            ">= 1",
        )
        if self.patience < 0:
            self.fail("patience", ">= 0 (0: no early stopping)")
        if not (
            0 <= self.validation_share < 1
            and 0 <= self.unseen_share < 1
            and self.validation_share + self.unseen_share < 1
        ):
            raise ConfigError(
                "train.validation_share and train.unseen_share must be in [0, 1) with a sum below 1, "
                f"got {self.validation_share} and {self.unseen_share}"
            )
        if self.patience and not self.validation_share:
            raise ConfigError("train.patience needs validation tracks (train.validation_share > 0)")
        if self.sl_head not in SL_HEADS:
            self.fail("sl_head", f"one of {', '.join(SL_HEADS)}")
        if self.sl_scale <= 0:
            self.fail("sl_scale", "> 0")
        if self.supcon_views < 2:
            self.fail("supcon_views", ">= 2 (a positive per anchor)")
        if self.batch_tracks < 2:
            self.fail("batch_tracks", ">= 2 (contrastive negatives)")
        if self.lr <= 0 or self.temperature <= 0 or self.weight_decay < 0:
            raise ConfigError("train.lr and train.temperature must be > 0, train.weight_decay >= 0")
        if len(self.widths) != 4 or min(self.widths) < 1:
            raise ConfigError(f"train.widths must list 4 positive channel counts, got {self.widths}")
        if self.min_track_observations < 2:
            raise ConfigError("train.min_track_observations must be >= 2 (a positive pair needs two views)")
        if not 0 <= self.augment_dropout < 1 or self.augment_shift_deg < 0:
            raise ConfigError("train.augment_dropout must be in [0, 1) and train.augment_shift_deg >= 0")
        if self.split not in ("track", "region"):
            self.fail("split", "track or region")
        if not 0 < self.region_share < 1 or self.region_block_m <= 0 or self.region_buffer_m < 0:
            raise ConfigError(
                "train.region_share must be in (0, 1), region_block_m > 0 and region_buffer_m >= 0; got "
                f"{self.region_share}, {self.region_block_m}, {self.region_buffer_m}"
            )
        if self.device not in ("auto", "cpu", "cuda"):
            self.fail("device", "auto, cpu or cuda")
        if self.threads < 0:
            self.fail("threads", ">= 0")


@dataclass
class EvaluateConfig(Section):
    """The paper's database/query protocol, plus bootstrap intervals and repeated draws."""

    NAME: ClassVar[str] = "evaluate"

    methods: list[str] = field(default_factory=list)  # empty = every method 05_train produced
    baselines: list[str] = field(default_factory=lambda: list(BASELINES))  # hand-made descriptors scored too
    # more descriptors scored after them: names registered under the `spl.descriptors` entry-point
    # group, or `module:Class` import paths (docs/descriptors.md)
    extra_descriptors: list[str] = field(default_factory=list)
    range_edges: list[float] = field(default_factory=lambda: [5.0, 10.0])  # bins <=5, (5,10], >10 m
    ks: list[int] = field(default_factory=lambda: [1, 5, 10])  # the tables' Recall@K
    curve_k: int = 25  # the Recall@K curve runs K = 1..curve_k
    n_seeds: int = 5  # repetitions of the database and query draws (seed + k)
    database_size: int = 0  # landmarks per database draw (queries' own always in); 0 = every common landmark
    extra_database_sizes: list[int] = field(default_factory=list)  # more tables at these sizes (paper: 359)
    bootstrap: int = 1000  # resamples (training seeds, draws and queries) for the confidence intervals
    min_queries: int = 20  # a table cell or figure point with fewer queries per draw shows "too few", no number
    query_sets: list[str] = field(default_factory=lambda: ["spl", "all", "bands"])  # spl | all | bands (per band)
    point_edges: list[int] = field(default_factory=lambda: [10, 30, 100, 300])  # point-count bands of the grid
    grid_range_edges: list[float] = field(default_factory=lambda: [5.0, 10.0, 15.0, 20.0, 25.0])  # its range bins
    ci: float = 0.95  # confidence level of the bootstrap intervals
    examples: int = 6  # queries shown with their top-5 retrievals
    fpfh_radius: float = 0.0  # fpfh's feature neighbourhood at the pole centre (m); 0 = image.radius
    fpfh_max_nn: int = 100  # at most this many neighbours in it (Open3D's tutorial value)
    fpfh_normal_radius: float = 0.5  # normals from neighbours within this radius (m) ...
    fpfh_normal_max_nn: int = 30  # ... at most this many

    def check(self) -> None:
        if self.fpfh_radius < 0 or self.fpfh_normal_radius <= 0 or min(self.fpfh_max_nn, self.fpfh_normal_max_nn) < 1:
            raise ConfigError(
                "evaluate.fpfh_radius must be >= 0 (0 = image.radius), fpfh_normal_radius > 0 and "
                f"fpfh_max_nn, fpfh_normal_max_nn >= 1; got {self.fpfh_radius}, {self.fpfh_normal_radius}, "
                f"{self.fpfh_max_nn}, {self.fpfh_normal_max_nn}"
            )
        spec = re.compile(r"^[A-Za-z_][\w.]*(:[A-Za-z_][\w.]*)?$")
        bad = [d for d in self.extra_descriptors if not isinstance(d, str) or not spec.match(d)]
        if bad or len(set(self.extra_descriptors)) != len(self.extra_descriptors):
            raise ConfigError(
                "evaluate.extra_descriptors must be distinct registered names or module:Class paths, "
                f"got {bad or self.extra_descriptors}"
            )
        if any(b not in BASELINES for b in self.baselines) or len(set(self.baselines)) != len(self.baselines):
            raise ConfigError(
                f"evaluate.baselines must be distinct names from {', '.join(BASELINES)}, got {self.baselines}"
            )
        unknown = [name for name in self.query_sets if name not in QUERY_SETS]
        if unknown:
            raise ConfigError(f"evaluate.query_sets: unknown set(s) {unknown} (known: {', '.join(QUERY_SETS)})")
        for name in ("point_edges", "grid_range_edges"):
            edges = getattr(self, name)
            if (
                not edges
                or sorted(edges) != list(edges)
                or len(set(edges)) != len(edges)
                or edges[0] <= (1 if name == "point_edges" else 0)
            ):
                raise ConfigError(
                    f"evaluate.{name} must be strictly increasing and above "
                    f"{1 if name == 'point_edges' else 0}, got {edges}"
                )
        if self.min_queries < 1:
            self.fail("min_queries", ">= 1")
        if sorted(self.range_edges) != list(self.range_edges) or any(e <= 0 for e in self.range_edges):
            self.fail("range_edges", "increasing and > 0")
        if not self.ks or min(self.ks) < 1 or self.curve_k < max(self.ks):
            self.fail("ks", f">= 1 and <= evaluate.curve_k ({self.curve_k})")
        if self.n_seeds < 1 or self.bootstrap < 1 or self.examples < 0:
            raise ConfigError("evaluate.n_seeds and evaluate.bootstrap must be >= 1, evaluate.examples >= 0")
        if not 0 < self.ci < 1:
            self.fail("ci", "in (0, 1)")
        sizes = [self.database_size, *self.extra_database_sizes]
        if min(sizes) < 0 or len(set(sizes)) != len(sizes):
            raise ConfigError(
                f"evaluate.database_size and evaluate.extra_database_sizes must be distinct and >= 0 "
                f"(0 = every common landmark), got {self.database_size} and {self.extra_database_sizes}"
            )


@dataclass
class SweepConfig(Section):
    """07_range_sweep: the twin's landmarks observed again from chosen distances (spl/stages/sweep/)."""

    NAME: ClassVar[str] = "sweep"

    distances_m: list[float] = field(default_factory=lambda: [3.0, 5.0, 7.5, 10.0, 15.0, 20.0, 25.0, 30.0])
    bearings: int = 4  # virtual sensors per landmark and distance (one per sector of 360 / bearings deg)
    candidate_bearings: int = 72  # directions tried per landmark and distance (seeded phase)
    clearance_m: float = 1.0  # free ground: no object within this of the virtual robot
    max_landmarks: int = 0  # 0 = every eligible landmark; else a seeded subset of this many
    effective_share: float = 0.5  # effective range: where Recall@1 falls below this share of its nearest value
    neighbourhood_m: float = (
        4.0  # rays cast: those that can reach within this of the pole (see spl/stages/sweep/render.py)
    )
    # occluded copies (spl/stages/sweep/occluders.py): the first `occluder_bearings` bearings of each
    # landmark and distance are cast again once per share, with panels in the scene that leave the
    # pole about that share of its returns; [] = none
    occluder_kept_shares: list[float] = field(default_factory=lambda: [0.3, 0.1, 0.03, 0.01])
    occluder_bearings: int = 1
    occluder_gap_m: float = 3.5  # the panels' plane in front of the pole (beyond image.radius); >= 1 m from the sensor
    point_edges: list[int] = field(default_factory=lambda: [5, 10, 30])  # bands 1-5, 6-10, 11-30, > 30 points

    def check(self) -> None:
        d = self.distances_m
        if not d or sorted(d) != list(d) or len(set(d)) != len(d) or d[0] <= 0:
            raise ConfigError(f"sweep.distances_m must be strictly increasing and > 0, got {d}")
        self.require(("bearings", "candidate_bearings"), lambda v: v >= 1, ">= 1")
        if self.candidate_bearings < self.bearings:
            raise ConfigError(
                f"sweep.candidate_bearings ({self.candidate_bearings}) must be >= sweep.bearings ({self.bearings})"
            )
        if self.clearance_m < 0 or self.max_landmarks < 0:
            raise ConfigError("sweep.clearance_m and sweep.max_landmarks must be >= 0")
        if not 0 < self.effective_share < 1:
            self.fail("effective_share", "in (0, 1)")
        if self.neighbourhood_m <= 0:
            self.fail("neighbourhood_m", "> 0")
        self.require(("occluder_kept_shares",), lambda v: all(0 < x < 1 for x in v), "shares in (0, 1)")
        self.require(
            ("occluder_bearings",), lambda v: 0 <= v <= self.bearings, f"in [0, sweep.bearings = {self.bearings}]"
        )
        self.require(("occluder_gap_m",), lambda v: v > 0, "> 0")
        e = self.point_edges
        if not e or sorted(e) != list(e) or len(set(e)) != len(e) or e[0] < 1:
            self.fail("point_edges", "strictly increasing and >= 1")


LOCALIZE_VIEWS = ("all", "spl")


@dataclass
class LocalizeConfig(Section):
    """08_localize: global localization from the poles in view (spl/stages/localize/)."""

    NAME: ClassVar[str] = "localize"

    stride_m: float = 20.0  # a place every this many metres of a test session's route
    window: int = 1  # poles observed in this many scans up to the place (1: one scan's view)
    window_m: float = 0.0  # ... or in every scan of this many metres of travel up to it (the larger window)
    odometry_translation: float = 0.02  # an earlier scan's poles through odometry: sd per axis, share of each step
    odometry_yaw_deg_per_m: float = 0.1  # ... and sd of each step's heading error, degrees per metre
    top_k: int = 5  # candidate landmarks per observed pole
    inlier_m: float = 1.0  # a pose's inlier: a pole within this of one of its candidates
    min_inliers: int = 3  # fewer: no fix (two poles always agree with some pose)
    max_hypotheses: int = 20000  # pair hypotheses scored per place (a seeded subset beyond)
    success_m: list[float] = field(default_factory=lambda: [0.5, 1.0, 2.0])  # position thresholds (yaw <= 5 deg)
    draws: int = 0  # 06's database draws used; 0 = every one
    geometry: bool = True  # also the geometry-only baseline (pole constellations, no descriptor)
    map_verified: bool = True  # also each descriptor's hypotheses verified against the whole map ("<method>+map")
    two_pole: bool = True  # and, where that finds no fix, two poles whose first candidates agree ("<method>+map2")
    #: which observed poles a place uses: every one ("all") and, on their own, the SPL ones ("spl")
    views: list[str] = field(default_factory=lambda: list(LOCALIZE_VIEWS))

    def check(self) -> None:
        if self.stride_m <= 0 or self.inlier_m <= 0:
            raise ConfigError(
                f"localize.stride_m and localize.inlier_m must be > 0, got {self.stride_m}, {self.inlier_m}"
            )
        self.require(("window", "top_k", "min_inliers", "max_hypotheses"), lambda v: v >= 1, ">= 1")
        if self.draws < 0:
            self.fail("draws", ">= 0 (0 = every draw of 06)")
        self.require(("window_m", "odometry_translation", "odometry_yaw_deg_per_m"), lambda v: v >= 0, ">= 0")
        d = self.success_m
        if not d or sorted(d) != list(d) or len(set(d)) != len(d) or d[0] <= 0:
            raise ConfigError(f"localize.success_m must be strictly increasing and > 0, got {d}")
        if (
            not self.views
            or any(v not in LOCALIZE_VIEWS for v in self.views)
            or len(set(self.views)) != len(self.views)
        ):
            raise ConfigError(
                f"localize.views must be distinct names from {', '.join(LOCALIZE_VIEWS)}, got {self.views}"
            )


BACKENDS = ("local", "dask")


@dataclass
class ParallelConfig(Section):
    """Where per-scan work runs (spl/compute/parallel.py). How, not what: outputs do not depend on it."""

    NAME: ClassVar[str] = "parallel"

    backend: str = "local"  # local: a process pool of `workers` here | dask: Dask distributed
    scheduler: str = ""  # dask: "" = a LocalCluster of `workers` processes for the run; else tcp://host:8786
    max_in_flight: int = 0  # dask: tasks submitted ahead of the one being written; 0 = 4 per worker
    allowed_failures: int = 3  # dask: a task whose worker died is retried on others this many times
    connect_timeout_s: float = 10.0  # dask: how long to wait for the scheduler at `scheduler`
    # dask: what one 05 training job needs of a worker, e.g. "GPU=1": only workers started with
    # `dask worker --resources GPU=1` take training; "" = any worker
    train_resources: str = ""

    def resources_of_training(self) -> dict[str, float]:
        """`train_resources` as Dask's resources ({"GPU": 1.0}; empty: none asked)."""
        out = {}
        for part in filter(None, (p.strip() for p in self.train_resources.split(","))):
            name, _, amount = part.partition("=")
            out[name.strip()] = float(amount)
        return out

    def check(self) -> None:
        if self.backend not in BACKENDS:
            self.fail("backend", f"one of {', '.join(BACKENDS)}")
        if self.scheduler and "://" not in self.scheduler:
            raise ConfigError(
                f"parallel.scheduler must be a scheduler address such as tcp://host:8786 (or empty), "
                f"got '{self.scheduler}'"
            )
        for part in filter(None, (p.strip() for p in self.train_resources.split(","))):
            name, equals, amount = part.partition("=")
            try:
                ok = bool(name.strip()) and bool(equals) and float(amount) > 0
            except ValueError:
                ok = False
            if not ok:
                raise ConfigError(
                    f"parallel.train_resources must be NAME=AMOUNT pairs separated by commas (e.g. GPU=1), "
                    f"got '{self.train_resources}'"
                )
        if self.max_in_flight < 0 or self.allowed_failures < 0 or self.connect_timeout_s <= 0:
            raise ConfigError(
                "parallel.max_in_flight and parallel.allowed_failures must be >= 0, parallel.connect_timeout_s > 0"
            )
