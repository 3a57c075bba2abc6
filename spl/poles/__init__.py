"""Poles as the study sees them: pole maps and matching (`pole_map`), landmarks across sessions
(`landmarks`), the per-scan observation cut (`observations`) and Pole-Images (`imaging`,
`scan_images`).
"""
