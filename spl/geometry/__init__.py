"""Frames, poses and the sensor: NCLT's frame and W (`frames`), CPU-independent elementary
functions (`libm`), the HDL-32E (`sensor`), where a local map reports poles (`extent`) and local
maps of scans (`local_maps`).
"""
