"""Stage 04_pole_image: one 80 x 360 Pole-Image per observation (Xie & Tanaka, arXiv 2510.17237).

The pure image builders (geometry, encodings and the choices the source leaves open) are
spl/poles/imaging.py and one scan's pool task spl/poles/scan_images.py; `stage.py` is the stage (ground
level, pool, streaming writer), `figures.py` its figures.
"""
