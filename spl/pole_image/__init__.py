"""Stage 04_pole_image: one 80 x 360 Pole-Image per observation (Xie & Tanaka, arXiv 2510.17237).

`imaging.py` holds the pure image builders (geometry, encodings and the choices the source
leaves open), `stage.py` the stage (ground level, pool, streaming writer), `figures.py` its
figures.
"""
