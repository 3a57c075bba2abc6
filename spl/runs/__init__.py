"""Runs and their records: run folders and atomic writes (`artifacts`), one reader per artifact
(`catalog`), content digests, `pipeline.run_stage`, large `.npy` rows.
"""
