"""Pole extractors of one local map, one call for every kind (`methods.extract`): this project's
(`extractor.py`) and Polex (`polex.py`), with the session-wide tree vote (`canopy.py`). 02_detect
runs them on every local map; 07_range_sweep on its rendered scans (its `detected` observations).
"""
