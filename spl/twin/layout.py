"""Sizes, counts, ranges and probabilities of the twin's procedural world, by object kind.

`spl/twin/world.py` places the objects; this module only names its numbers. Lengths are in
metres (suffix _M), angles in radians (_RAD). A `(lo, hi)` pair is the range of a uniform
draw; where it feeds `Generator.integers`, `hi` is exclusive. Densities are counts per
DENSITY_LENGTH_M of the first session's route and live in TwinConfig (`*_density`), as do
the clearances from path and poles that all kinds share (`path_clearance_m`,
`pole_clearance_m`); the `*_EXTRA_*` values below widen those for one kind.

Changing any value here changes the generated world (and every digest of it).
"""

# --------------------------------------------------------------------------- ids and streams

#: First object id of non-pole objects; poles use object id = pole_id (1..), terrain 0.
OTHER_ID_BASE = 100_000
TERRAIN_ID = 0
#: Seed-sequence tags: the static world and each session's variations draw from separate
#: streams, so re-drawing one session never shifts the static world.
RNG_STREAM_STATIC = 1
RNG_STREAM_SESSION = 2
RNG_STREAM_BRANCHES = 3  # the trees' branches draw from their own stream: without them, nothing moves
RNG_STREAM_GROUND_LOSS = 4  # each session's lost ground (`ground_loss_share`), drawn after nothing else

# --------------------------------------------------------------------------- whole world

#: Path length a density refers to ("per 100 m of path").
DENSITY_LENGTH_M = 100.0
#: Poles are meshed, and the meshed area's bounds reach, this far beyond the object
#: corridor (cfg.corridor_m).
MESH_MARGIN_M = 20
#: Spacing of the real NCLT path samples (`mappos`); turns a distance along the path into
#: a number of path indices.
PATH_STEP_M = 0.55

# --------------------------------------------------------------------------- poles

POLE_TYPES = ("utility", "lamp", "sign", "column")
#: (radius range m, height range m, shaft material) per pole type
POLE_DIMENSIONS = {
    "utility": ((0.12, 0.18), (7.0, 12.0), "wood"),
    "lamp": ((0.06, 0.12), (4.0, 8.0), "painted_metal"),
    "sign": ((0.03, 0.05), (2.0, 3.5), "metal"),
    "column": ((0.20, 0.35), (3.0, 6.0), "concrete"),
}
#: Shafts start this far below the ground: the meshed terrain interpolates between grid
#: nodes, and must not leave a gap at the foot.
POLE_FOOTING_M = 0.3
# utility poles: most carry a cross-arm near the top; cfg.pole_attachment_prob a transformer
CROSSARM_PROB = 0.7
CROSSARM_DROP_M = 0.4  # arm centre below the pole top
CROSSARM_SIZE_M = (0.12, 2.4, 0.12)  # along the view line, across it (the arm), vertical
TRANSFORMER_GAP_M = 0.3  # centre offset from the shaft surface, towards the path
TRANSFORMER_HEIGHT_FRACTION = 0.65  # centre height as a share of the pole height
TRANSFORMER_SIZE_M = (0.55, 0.55, 0.9)
# lamp poles: an arm with a head over the path, else a post-top lantern
LAMP_ARM_PROB = 0.6
LAMP_ARM_LENGTH_M = (1.0, 2.0)
LAMP_ARM_SECTION_M = 0.08  # width and height of the arm
LAMP_ARM_DROP_M = 0.05  # arm centre below the pole top
LAMP_HEAD_SIZE_M = (0.55, 0.28, 0.16)
LAMP_HEAD_DROP_M = 0.15  # head centre below the pole top, at the arm's end
LANTERN_SIZE_M = (0.38, 0.38, 0.5)  # sits on the pole top
# sign poles: always one plate near the top, sometimes a second, smaller one below it
SIGN_PLATE_SIDE_M = (0.45, 0.9)  # width and height, drawn separately
SIGN_PLATE_THICKNESS_M = 0.03
SIGN_PLATE_GAP_M = 0.03  # plate centre offset from the shaft surface, towards the path
SECOND_SIGN_PROB = 0.3
SECOND_SIGN_SIZE_M = (0.6, 0.03, 0.3)
SECOND_SIGN_DROP_M = 0.35  # centre below the first plate's bottom edge
# every non-sign pole: a sign or electrical box at head height, rarer than the main attachment
POLE_BOX_PROB_SCALE = 0.6  # times cfg.pole_attachment_prob
POLE_BOX_GAP_M = 0.12  # centre offset from the shaft surface, towards the path
POLE_BOX_Z_M = (1.2, 1.8)  # centre above the pole's ground
POLE_BOX_SIZE_M = (0.3, 0.22, 0.5)

# --------------------------------------------------------------------------- buildings

#: Candidates drawn per wanted building: most are rejected, the real poles are dense near
#: the path.
BUILDING_CANDIDATES_PER_TARGET = 25
#: Lateral offset drawn with each candidate spot; unused (the setback places the building)
#: but drawn, because it is part of the random stream.
BUILDING_CANDIDATE_OFFSET_M = (0, 1)
BUILDING_HALF_LENGTH_M = (6, 30)  # along the path
BUILDING_HALF_WIDTH_M = (5, 15)  # across the path
#: Mean of the exponential extra setback beyond cfg.building_setback_m: most facades are
#: near the minimum, a few far back.
BUILDING_EXTRA_SETBACK_MEAN_M = 14.0
BUILDING_YAW_SIGMA_RAD = 0.08  # deviation from the local path direction
BUILDING_SAMPLE_SPACING_M = 1.0  # footprint grid for the clearance tests
BUILDING_POLE_CLEAR_M = 1.5
BUILDING_GAP_M = 5.0  # minimum gap between two buildings
#: Heights (m) of 1-2 and of 3-5 storey buildings, and the shares of the two.
BUILDING_LOW_HEIGHT_M = (4, 9)
BUILDING_TALL_HEIGHT_M = (9, 18)
BUILDING_HEIGHT_CLASS_PROB = [0.6, 0.4]
#: Footprint grid on which the lowest ground is sought (the building stands on it, so no
#: corner floats on sloped ground).
BUILDING_GROUND_SAMPLE_M = 4.0
BUILDING_FOOTING_M = 0.5  # the box starts this far below that lowest ground
#: Roof structures (plant rooms) on some buildings break the flat-box skyline.
ROOF_STRUCTURE_PROB = 0.5
ROOF_STRUCTURE_SCALE = (0.3, 0.8)  # half length and half width, as shares of the building's
ROOF_STRUCTURE_HEIGHT_M = 2.5

# --------------------------------------------------------------------------- trees

#: Trees grow in groves: one grove centre per this many wanted trees, ...
TREES_PER_GROVE = 4
#: ... each with 1 + Poisson(this) trees (before the clearance tests thin them) ...
GROVE_EXTRA_TREES_MEAN = 4.0
#: ... scattered about the centre with this sigma (m per axis).
GROVE_SPREAD_M = 6.0
GROVE_OFFSET_M = (3.0, 45)  # grove centre from the path
TREE_PATH_EXTRA_CLEAR_M = 1.0  # crowns overhang the trunk
TREE_POLE_EXTRA_CLEAR_M = 1.0
TREE_FOOTPRINT_CLEAR_M = 3.0
TREE_SPACING_M = 3.5  # minimum trunk spacing
TRUNK_RADIUS_M = (0.1, 0.35)
TRUNK_HEIGHT_M = (1.8, 3.5)  # the trunk top; the crown is placed above it
TRUNK_FOOTING_M = 0.2  # the trunk starts this far below the ground
CROWN_RADIUS_M = (1.5, 4.0)
#: The crown centre sits this many crown radii above the trunk top; the trunk runs up to it.
CROWN_CENTRE_RISE = 0.8
#: Top of the crown above the trunk top, in crown radii (centre rise + one radius); only the
#: recorded object height uses it.
CROWN_TOP_RISE = 1.8
#: A crown is a cluster of ellipsoid clumps; clump 0 is the core every session keeps, the
#: others are present in a session with probability cfg.foliage_density.
CROWN_CLUMPS = 10
CLUMP_DISTANCE = (0.2, 0.65)  # clump centre from the crown centre, in crown radii
CLUMP_SIZE = (0.4, 0.6)  # clump radius, in crown radii
CLUMP_OFFSET_SQUASH = (1, 1, 0.8)  # crowns are wider than tall: x, y, z factor of the offset
CLUMP_RADII_SQUASH = (1, 1, 0.85)  # and of each clump's radii
#: Branches (`branches_per_tree`): primaries leave the trunk's top metre at this elevation (deg)
#: and azimuth spread evenly with jitter, as long as this share of the crown radius; each carries
#: two secondaries from part way along, deviating by up to these angles, half as long and thick.
BRANCH_START_BELOW_TOP_M = (0.0, 1.0)
BRANCH_ELEVATION_DEG = (25.0, 65.0)
BRANCH_LENGTH_CROWN_RADII = (0.8, 1.2)
BRANCH_RADIUS_M = (0.03, 0.07)
SECONDARY_ALONG = (0.35, 0.8)
SECONDARY_DEVIATION_DEG = (35.0, 20.0)  # azimuth, elevation

# --------------------------------------------------------------------------- bushes

BUSH_CANDIDATES_PER_TARGET = 2
BUSH_OFFSET_M = (2.2, 20)
BUSH_PATH_EXTRA_CLEAR_M = 0.6
BUSH_FOOTPRINT_CLEAR_M = 1.5
BUSH_RADIUS_XY_M = (0.4, 1.3)  # x and y radius, drawn separately
BUSH_RADIUS_Z_M = (0.3, 0.8)
#: The centre sits this many vertical radii above the ground: the lowest 0.3 radius is
#: sunk, so the bush meets the ground without a gap.
BUSH_CENTRE_RISE = 0.7

# --------------------------------------------------------------------------- walls and fences

LINEAR_CANDIDATES_PER_TARGET = 3
WALL_OFFSET_M = (2.5, 9)  # from the path
WALL_LENGTH_M = (5, 25)
FENCE_OFFSET_M = (3, 12)
FENCE_LENGTH_M = (8, 40)
LINEAR_FOOTPRINT_HALF_WIDTH_M = 0.2  # half width of the footprint used for clearances
LINEAR_SAMPLE_SPACING_M = 0.8  # footprint grid for the clearance tests
LINEAR_FOOTPRINT_CLEAR_M = 1.0  # from buildings and earlier walls and fences
LINEAR_TREE_CLEAR_M = 0.8  # from tree trunks
LINEAR_WIDTH_M = 0.3  # wall thickness; also the width recorded for fences
WALL_HEIGHT_M = (0.5, 1.2)  # above the lowest ground along the wall
WALL_FOOTING_M = 0.2  # the wall starts this far below that ground
FENCE_HEIGHT_M = (1.1, 1.8)
FENCE_POST_SPACING_M = 2.5  # at most; the posts divide the length evenly
FENCE_POST_RADIUS_M = 0.035
FENCE_POST_FOOTING_M = 0.1  # posts start this far below their ground
FENCE_TOP_RAIL_DROP_M = 0.05  # top rail centre below the fence height
FENCE_LOW_RAIL_Z_M = 0.35  # bottom rail centre above the lowest ground
FENCE_RAIL_SECTION_M = (0.04, 0.05)  # rail width and height

# --------------------------------------------------------------------------- street furniture

FURNITURE_CANDIDATES_PER_TARGET = 3
FURNITURE_OFFSET_M = (2.2, 6)  # from the path: they stand by the walkway
FURNITURE_POLE_EXTRA_CLEAR_M = 0.5
FURNITURE_FOOTPRINT_CLEAR_M = 1.0
#: Recorded footprint width and height of benches and bike racks.
FURNITURE_WIDTH_M = 0.6
FURNITURE_HEIGHT_M = 0.8
# benches: a seat, a backrest behind it and two end legs; the seat length is the bench's
BENCH_SEAT_SIZE_M = (1.8, 0.45, 0.06)
BENCH_SEAT_Z_M = 0.42  # seat centre above the ground
BENCH_BACK_SIZE_M = (1.8, 0.05, 0.42)
BENCH_BACK_OFFSET_M = 0.22  # behind the seat centre
BENCH_BACK_Z_M = 0.7
BENCH_LEG_SIZE_M = (0.06, 0.45, 0.42)
BENCH_LEG_OFFSET_M = 0.8  # either side of the seat centre, along the bench
BENCH_LEG_Z_M = 0.2
# bike racks: a row of inverted-U loops (two legs and a top bar each)
BIKE_RACK_LOOPS = (3, 7)  # integers: high exclusive
BIKE_RACK_LOOP_SPACING_M = 0.8
BIKE_RACK_LEG_OFFSET_M = 0.3  # either side of the loop centre, across the rack
BIKE_RACK_LEG_SIZE_M = (0.05, 0.05, 0.8)
BIKE_RACK_LEG_Z_M = 0.4
BIKE_RACK_BAR_SIZE_M = (0.05, 0.65, 0.05)
BIKE_RACK_BAR_Z_M = 0.8

# --------------------------------------------------------------------------- parked cars

#: Cars are parked in rows; the number of rows is the wanted car count over this (the mean
#: of CAR_ROW_CARS, before gaps and clearance tests).
CAR_ROW_MEAN_CARS = 4
CAR_ROW_CARS = (1, 8)  # integers: high exclusive
CAR_ROW_OFFSET_M = (4.0, 12.0)  # from the path
CAR_SPACING_M = 2.7  # along the path between successive slots of a row
CAR_GAP_PROB = 0.25  # a slot of a row stays empty
CAR_YAW_SIGMA_RAD = 0.05  # deviation from the local path direction
CAR_PATH_EXTRA_CLEAR_M = 1.2
CAR_POLE_EXTRA_CLEAR_M = 1.2
CAR_FOOTPRINT_CLEAR_M = 1.5
CAR_TREE_CLEAR_M = 2.5  # strictly more than this from any trunk
CAR_BODY_SIZE_M = (4.5, 1.8, 0.8)  # its length and width are the car's
CAR_BODY_Z_M = 0.65  # body centre above the ground; the gap below stands in for the wheels
CAR_CABIN_SIZE_M = (2.4, 1.6, 0.55)
CAR_CABIN_BACK_M = 0.3  # cabin centre behind the body centre
CAR_CABIN_Z_M = 1.3
CAR_HEIGHT_M = 1.6  # recorded height (cabin top, rounded)

# --------------------------------------------------------------------------- pedestrians

PEDESTRIAN_MAX_OFFSET_M = 10.0  # from the path; the minimum is the path clearance
PEDESTRIAN_FOOTPRINT_CLEAR_M = 0.5
PEDESTRIAN_SCALE = (0.9, 1.1)  # body size factor applied to every part below
PEDESTRIAN_LEGS_SIZE_M = (0.32, 0.22, 0.9)
PEDESTRIAN_LEGS_Z_M = 0.45
PEDESTRIAN_TORSO_SIZE_M = (0.45, 0.26, 0.64)  # its width is the recorded length
PEDESTRIAN_TORSO_Z_M = 1.22
PEDESTRIAN_HEAD_RADII_M = (0.1, 0.1, 0.12)
PEDESTRIAN_HEAD_Z_M = 1.65
PEDESTRIAN_WIDTH_M = 0.3  # recorded
PEDESTRIAN_HEIGHT_M = 1.75  # recorded, at scale 1
