"""Stage 03_track: tracks of each session's poles, common landmarks, per-scan observations.

`tracker.py` tracks one session's detections, `landmarks.py` matches tracks across the
sessions, `observations.py` cuts every scan's sighting of every track, `scoring.py` scores
tracking against the twin's true poles, `stage.py` runs it and `figures.py` draws it.
"""
