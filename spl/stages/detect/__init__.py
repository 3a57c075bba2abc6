"""Stage 02_detect: poles in local maps of each session, scored against a reference pole map.

The local maps are spl/geometry/local_maps.py, the extractors spl/extractors/, the pole map reader and
matcher spl/poles/pole_map.py; here `scoring.py` scores per local map and merged, `real_polex.py` holds
the shipped real Polex output a run is held against, `stage.py` runs it all on the process pool
and `figures.py` draws the stage's figures.
"""
