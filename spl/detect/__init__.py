"""Stage 02_detect: poles in local maps of each session, scored against a reference pole map.

`maps.py` builds local maps, `extractor.py` finds poles in one, `canopy.py` takes the
session-wide tree vote, `scoring.py` scores against the reference map, `stage.py` runs it
all on the process pool and `figures.py` draws the stage's figures.
"""
