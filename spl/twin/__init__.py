"""The NCLT twin: simulated NCLT sessions built from real NCLT geometry (`spl synth`).

World (`world.py`): the 1,205 real NCLT ground-truth poles (PRBonn/pole-localization, MIT)
with types and dimensions, the real 6.47 km path, procedural campus surroundings, terrain
from the real relief. Route (`route.py`): the path at Segway speed, 10 Hz. Sensor
(`sensor_model.py`): the HDL-32E as measured on the real NCLT scan, cast with Open3D.
Writer (`writer.py`): NCLT layout plus poles_gt.csv, objects.csv, per-point labels and
twin.json; atomic, resumable, deterministic. Figures (`plots.py`), calibration statistics
(`calibration.py`).
"""

from spl.twin.config import PROFILES, TwinConfig, twin_profile
from spl.twin.writer import DEFAULT_SESSIONS, LABEL_DTYPE, TwinOutputError, is_complete, synth


def plot_twin_map(ax, out):
    """Draw poles by type, building footprints, trees and every session's route of the twin in `out`."""
    from spl.twin.plots import plot_twin_map as _plot

    return _plot(ax, out)


def compare_with_real(out, session=None, utime=None, **kwargs):
    """Figure: the real NCLT scan and a twin scan side by side (bird's-eye, range and per-laser histograms)."""
    from spl.twin.plots import compare_with_real as _compare

    return _compare(out, session, utime, **kwargs)


__all__ = ["DEFAULT_SESSIONS", "LABEL_DTYPE", "PROFILES", "TwinConfig", "TwinOutputError", "compare_with_real",
           "is_complete", "plot_twin_map", "synth", "twin_profile"]
