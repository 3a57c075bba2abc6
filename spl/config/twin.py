"""Every parameter of the NCLT twin, as one flat typed dataclass with named profiles.

Fields are plain int/float/str/bool (or lists of those) so that the study's config loader
can set them with ``--set twin.<field>=value``. Defaults describe a university campus and
the NCLT HDL-32E as measured on the real scan in `spl/data/nclt_sample` (see
`spl/twin/sensor_model.py` for the measurements behind the sensor defaults).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import ClassVar

from spl.config.checks import Section
from spl.errors import ConfigError
from spl.geometry import sensor


@dataclass
class TwinConfig(Section):
    """All parameters of the NCLT twin (world, route, sensor, output)."""

    NAME: ClassVar[str] = "twin"

    # --- real geometry ---------------------------------------------------------------
    #: pole map .npz with array `poleparams` (N, 3); "" = the shipped NCLT ground-truth map
    pole_map: str = ""
    #: path .npz with array `mappos` (N, 2); "" = the shipped real NCLT path
    path_map: str = ""

    # --- extent: which part of the real path is driven --------------------------------
    #: first index into `mappos` (the real path, ~0.55 m spacing) of the driven stretch
    path_start: int = 0
    #: number of `mappos` positions driven (0 = to the end of the path)
    path_length: int = 0
    #: keep every scan_stride-th 10 Hz scan (the others are not cast, only timed)
    scan_stride: int = 1
    #: stop after this many written scans per session (0 = no limit)
    max_scans: int = 0

    # --- route / motion ------------------------------------------------------------
    #: Segway cruise speed (m/s); NCLT's Segway drives at about 1-1.5 m/s
    speed_mps: float = 1.2
    #: relative speed variation along the route (slow sinusoid + noise)
    speed_variation: float = 0.15
    #: amplitude of the body's pitch oscillation (deg); the Segway balances in pitch
    pitch_osc_deg: float = 1.0
    #: amplitude of the body's roll oscillation (deg)
    roll_osc_deg: float = 0.4
    #: period of the pitch/roll oscillation (s)
    osc_period_s: float = 2.5
    #: smoothing window of the heading along the path (m), removes the 0.5 m sampling jitter
    heading_smoothing_m: float = 3.0
    #: sigma of the smooth ground-truth pose error of each session (m); real NCLT GT has ~cm error
    gt_noise_m: float = 0.03
    #: sigma of the ground-truth yaw error (deg)
    gt_noise_yaw_deg: float = 0.1

    # --- sessions: how the days differ ----------------------------------------------------
    # Every field here is a list with one entry per session, in the order the sessions are
    # written (`data.sessions`); a session past a list's end takes its last entry. Nothing
    # else in the twin depends on which session or date it is.
    #: share of each session's route driven in reverse direction (a contiguous last part)
    reverse_fraction: list[float] = field(default_factory=lambda: [0.0, 0.4])
    #: lateral offset of each session's route from the real path (m, to the left)
    lateral_offset_m: list[float] = field(default_factory=lambda: [0.0, 0.6])
    #: the route each session drives: "" = the shared path (`path_map`, `path_start`, `path_length`),
    #: offset and partly reversed as above; "real:<date>" = NCLT's recorded route of that session,
    #: driven as recorded (no offset, no reversal; shipped: real:2012-01-15, spl/data/nclt_polex/)
    session_route: list[str] = field(default_factory=lambda: [""])
    #: share of the poles that change at each session (entry 0 unused): half of them are removed
    #: from that session on, half are added (absent in the sessions before it)
    pole_change_fraction: list[float] = field(default_factory=lambda: [0.0, 0.04])
    #: foliage scale (crown and bush size factor) per session
    foliage_scale: list[float] = field(default_factory=lambda: [0.9, 1.1])
    #: foliage density (share of crown clumps present) per session; 0 = bare trees (no crowns)
    foliage_density: list[float] = field(default_factory=lambda: [0.75, 1.0])
    #: parked cars per 100 m of path, per session (drawn anew each session)
    car_density: list[float] = field(default_factory=lambda: [4.0])
    #: pedestrians per 100 m of path, per session (drawn anew each session)
    pedestrian_density: list[float] = field(default_factory=lambda: [3.0])
    #: share of the ground that returns nothing, per session (drawn anew each session): wet, dark or
    #: specular patches, where the real scan's lowest lasers lose whole stretches of ground;
    #: 0 = none. 0.25 with 1 m patches is what `scripts/fit_ground_loss.py` fits to the real
    #: scan (docs/fit_ground_loss.csv); configs/twin-before-ground-loss.yaml is the twin without it
    ground_loss_share: list[float] = field(default_factory=lambda: [0.25])
    #: size of those patches: the smoothing (m, a Gaussian's sigma) of the white noise thresholded into them
    ground_loss_patch_m: float = 1.0

    #: probability that a beam goes through one crown clump (leaf gaps); a crown has up to 10
    #: overlapping clumps; real leafy crowns let a good part of the beams through
    foliage_transmission: float = 0.5

    # --- world -------------------------------------------------------------------------
    #: half-width of the corridor about the driven path in which the world is built (m)
    corridor_m: float = 80.0
    #: buildings per 100 m of path (each side considered)
    building_density: float = 3.0
    #: minimum distance of a building facade from the path (m)
    building_setback_m: float = 9.0
    #: trees per 100 m of path
    tree_density: float = 20.0
    #: primary branches per tree (each with two secondary ones), thin bark cylinders from the trunk
    #: top up into the crown, in every session: what a bare tree returns; 0 = none
    branches_per_tree: int = 0
    #: bushes per 100 m of path
    bush_density: float = 20.0
    #: low walls per 100 m of path
    wall_density: float = 2.0
    #: fences per 100 m of path
    fence_density: float = 1.5
    #: benches per 100 m of path
    bench_density: float = 1.5
    #: bike racks per 100 m of path
    bike_rack_density: float = 0.6
    #: minimum clearance of any object from the path centre line (m)
    path_clearance_m: float = 1.8
    #: minimum clearance of any object from a pole (m)
    pole_clearance_m: float = 0.8
    #: terrain grid spacing (m)
    terrain_cell_m: float = 1.0
    #: amplitude of small-scale terrain roughness (m)
    terrain_roughness_m: float = 0.04
    #: scale the real terrain relief (from the pole map's z column) by this factor
    terrain_relief_scale: float = 1.0
    #: pole type shares: utility, lamp, sign, column (normalised)
    pole_type_shares: list[float] = field(default_factory=lambda: [0.25, 0.4, 0.27, 0.08])
    #: probability that a pole carries an attachment (box, sign plate, cross-arm)
    pole_attachment_prob: float = 0.35

    # --- sensor ------------------------------------------------------------------------
    #: number of lasers used (the HDL-32E has 32; fewer keeps the first ids)
    n_lasers: int = sensor.N_LASERS
    #: azimuth step of each laser (deg); 0.122 measured on the real scan
    azimuth_step_deg: float = 0.122
    #: maximum range (m)
    max_range_m: float = 100.0
    #: near-range blanking (m): the real scan has no return closer than 2.00 m
    min_range_m: float = 2.0
    #: range noise sigma (m)
    range_noise_m: float = 0.02
    #: random dropout probability of a return
    dropout_prob: float = 0.05
    #: returns whose received signal (reflectivity*cos(incidence)*(20 m/r)^2) is below this
    #: are lost; models the sparse dark/grazing ground of the real scan
    signal_threshold: float = 0.08
    #: centre (deg, body azimuth atan2(y_right, x_fwd)) of the rear sector without returns
    rear_blind_center_deg: float = 183.0
    #: width (deg) of that sector; 0 disables it (real scan: 173..193 deg has no return)
    rear_blind_width_deg: float = 20.0
    #: model the body-fixed object seen 2.0-2.2 m behind the sensor in every real scan
    rear_fixture: bool = True
    #: intensity = 255 * gain * reflectivity * ((1 - w) + w cos(incidence)), clipped to 1..255;
    #: the real scan is mostly saturated (median 255, 5th percentile 155), even on the ground
    intensity_gain: float = 2.2
    #: w above: how much intensity falls with incidence (real ground at grazing angles stays bright)
    intensity_incidence_weight: float = 0.4
    #: intensity noise sigma (counts)
    intensity_noise: float = 12.0

    # --- output ------------------------------------------------------------------------
    #: utime of the first scan of each session is derived from the date at this UTC hour
    start_hour_utc: int = 14

    def check(self) -> None:
        bad = self.fail
        positive = [
            "speed_mps",
            "osc_period_s",
            "corridor_m",
            "terrain_cell_m",
            "azimuth_step_deg",
            "max_range_m",
            "heading_smoothing_m",
            "intensity_gain",
            "ground_loss_patch_m",
        ]
        for name in positive:
            if not getattr(self, name) > 0:
                bad(name, "> 0")
        non_negative = [
            "path_start",
            "path_length",
            "max_scans",
            "speed_variation",
            "pitch_osc_deg",
            "roll_osc_deg",
            "gt_noise_m",
            "gt_noise_yaw_deg",
            "building_density",
            "building_setback_m",
            "tree_density",
            "branches_per_tree",
            "bush_density",
            "wall_density",
            "fence_density",
            "bench_density",
            "bike_rack_density",
            "path_clearance_m",
            "pole_clearance_m",
            "terrain_roughness_m",
            "terrain_relief_scale",
            "min_range_m",
            "range_noise_m",
            "signal_threshold",
            "rear_blind_width_deg",
            "intensity_noise",
        ]
        for name in non_negative:
            if getattr(self, name) < 0:
                bad(name, ">= 0")
        unit = [
            "dropout_prob",
            "pole_attachment_prob",
            "intensity_incidence_weight",
            "foliage_transmission",
        ]
        for name in unit:
            if not 0 <= getattr(self, name) <= 1:
                bad(name, "in [0, 1]")
        if self.speed_variation >= 1:
            bad("speed_variation", "< 1 (the Segway never stops or reverses)")
        if self.scan_stride < 1:
            bad("scan_stride", ">= 1")
        if not 1 <= self.n_lasers <= sensor.N_LASERS:
            bad("n_lasers", f"in 1..{sensor.N_LASERS}")
        if self.azimuth_step_deg > 45:
            bad("azimuth_step_deg", "<= 45")
        if self.min_range_m >= self.max_range_m:
            bad("min_range_m", f"< twin.max_range_m ({self.max_range_m})")
        if self.max_range_m > 160:
            bad("max_range_m", "<= 160 (the velodyne_sync format holds +-100 m per axis)")
        if self.rear_blind_width_deg >= 360:
            bad("rear_blind_width_deg", "< 360")
        if len(self.pole_type_shares) != 4 or min(self.pole_type_shares) < 0 or sum(self.pole_type_shares) <= 0:
            bad("pole_type_shares", "4 non-negative shares (utility, lamp, sign, column) with a positive sum")
        per_session = {
            "foliage_scale": (lambda v: v > 0, "> 0"),
            "foliage_density": (lambda v: 0 <= v <= 1, "in [0, 1]"),
            "reverse_fraction": (lambda v: 0 <= v <= 1, "in [0, 1]"),
            "lateral_offset_m": (lambda v: abs(v) <= 5, "within +-5 m"),
            "pole_change_fraction": (lambda v: 0 <= v <= 1, "in [0, 1]"),
            "car_density": (lambda v: v >= 0, ">= 0"),
            "pedestrian_density": (lambda v: v >= 0, ">= 0"),
            "ground_loss_share": (lambda v: 0 <= v < 1, "in [0, 1)"),
        }
        for name, (test, rule) in per_session.items():
            values = getattr(self, name)
            if not values or not all(test(v) for v in values):
                bad(name, f"a non-empty list (one entry per session) of values {rule}")
        if not self.session_route or not all(r == "" or r in REAL_ROUTES for r in self.session_route):
            bad("session_route", f"a non-empty list (one entry per session) of '' or {', '.join(REAL_ROUTES)}")
        if not 0 <= self.start_hour_utc <= 23:
            bad("start_hour_utc", "in 0..23")

    def session_value(self, name: str, k: int) -> float:
        """Session k's entry of the per-session list `name`; sessions past its end take the last."""
        values = getattr(self, name)
        return values[min(k, len(values) - 1)]

    def to_dict(self) -> dict:
        """Plain-JSON dict of every field (what twin.json records)."""
        return dataclasses.asdict(self)


#: Per-session fields that were single values when the twin had one test session: the old
#: name, today's name and the list the old value means. An older run's config.yaml and an older
#: twin's twin.json are read through `with_session_lists`, so both still load and compare equal
#: (a twin written then is byte for byte what today's code writes for the converted values).
ONE_TEST_SESSION_FIELDS = {
    "test_reverse_fraction": ("reverse_fraction", lambda v: [0.0, v]),
    "test_lateral_offset_m": ("lateral_offset_m", lambda v: [0.0, v]),
    "pole_change_fraction": ("pole_change_fraction", lambda v: [0.0, v]),
    "car_density": ("car_density", lambda v: [v]),
    "pedestrian_density": ("pedestrian_density", lambda v: [v]),
}


#: Fields added since twins were first written, with the value that reproduces what a twin written
#: before them did: a twin.json without one still equals today's default.
ADDED_FIELDS = {"session_route": [""], "branches_per_tree": 0, "ground_loss_share": [0.0], "ground_loss_patch_m": 1.0}


def session_lists(values: dict) -> dict:
    """`values` (twin field -> value) with every old single-value field as today's list."""
    values = dict(values)
    for old, (new, as_list) in ONE_TEST_SESSION_FIELDS.items():
        if old in values and not isinstance(values[old], list):
            values[new] = as_list(values.pop(old))
    return values


def with_session_lists(values: dict) -> dict:
    """A *recorded* twin section (a twin.json's, a run's config.yaml): its old single-value fields as
    today's lists, and the fields added since at the value a twin written before them had. Never
    for a partial override (a YAML file, `--set`): its missing fields take today's defaults."""
    return session_lists({**ADDED_FIELDS, **values})


#: quick: a 130 m stretch of the path (67 poles within 30 m of the route), ~235 scans per session.
_PROFILES = {
    "quick": dict(path_start=730, path_length=240, scan_stride=4, max_scans=0),
    # paper: the whole 6.47 km path; every 20th scan (2 s, ~2.4 m apart) keeps a session < 2 GB.
    "paper": dict(path_start=0, path_length=0, scan_stride=20, max_scans=0),
    # fullrate: the first quarter of the path (3,250 of its 12,999 positions, ~1.6 km) at NCLT's
    # own 10 Hz, every scan written: ~13,500 scans per session, 20x the paper twin's per metre.
    "fullrate": dict(path_start=0, path_length=3250, scan_stride=1, max_scans=0),
}
#: seasons: the paper's extent on four real NCLT dates, 2012-01-15, 2012-05-26, 2012-08-04 and
#: 2012-11-16, in that order. January drives NCLT's recorded route of 2012-01-15 (7.52 km),
#: the others the shared path. Winter has bare trees (no crown clumps) and dormant, smaller
#: bushes; May and August are the paper profile's two days; November keeps a third of the
#: crowns. Each day drives its own offset and reversed part, and poles change between days.
SEASON_DATES = ["2012-01-15", "2012-05-26", "2012-08-04", "2012-11-16"]
#: Recorded NCLT routes a session can drive (`session_route`), each shipped in spl/data/.
REAL_ROUTES = ("real:2012-01-15",)
_PROFILES["seasons"] = dict(
    _PROFILES["paper"],
    session_route=["real:2012-01-15", ""],
    foliage_scale=[0.6, 0.9, 1.1, 0.9],
    foliage_density=[0.0, 0.75, 1.0, 0.35],
    reverse_fraction=[0.25, 0.0, 0.4, 0.6],
    lateral_offset_m=[0.3, 0.0, 0.6, -0.4],
    pole_change_fraction=[0.0, 0.02, 0.04, 0.02],
    car_density=[4.0],
    pedestrian_density=[1.5, 3.0, 3.0, 2.0],
)


def twin_profile(name: str) -> TwinConfig:
    """The named profile ("quick", "paper", "fullrate" or "seasons") as a validated TwinConfig."""
    if name not in _PROFILES:
        raise ConfigError(f"unknown twin profile {name!r}; known profiles: {', '.join(sorted(_PROFILES))}")
    cfg = TwinConfig(**_PROFILES[name])
    cfg.validate()
    return cfg


TWIN_PROFILES = tuple(sorted(_PROFILES))
