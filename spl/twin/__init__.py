"""The NCLT twin: simulated NCLT sessions built from real NCLT geometry (`spl synth`).

World (`world.py`): the 1,205 real NCLT ground-truth poles (PRBonn/pole-localization, MIT)
with types and dimensions, the real 6.47 km path, procedural campus surroundings, terrain
from the real relief. Route (`route.py`): the path at Segway speed, 10 Hz. Sensor
(`sensor_model.py`): the HDL-32E as measured on the real NCLT scan, cast with Open3D.
Writer (`writer.py`): NCLT layout plus poles_gt.csv, objects.csv, per-point labels and
twin.json; atomic, resumable, deterministic. Figures (`plots.py`), calibration statistics
(`calibration.py`). Its parameters are `spl.config.TwinConfig` (the `twin` section).
"""

from spl.twin.writer import DEFAULT_SESSIONS, LABEL_DTYPE, TwinOutputError, is_complete, synth

__all__ = ["DEFAULT_SESSIONS", "LABEL_DTYPE", "TwinOutputError", "is_complete", "synth"]
