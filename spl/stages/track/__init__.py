"""Stage 03_track: tracks of each session's poles, common landmarks, per-scan observations.

`tracker.py` tracks one session's detections; the landmark matching across sessions is
spl/poles/landmarks.py and the per-scan cut spl/poles/observations.py (07 cuts its rendered scans with it);
`scoring.py` scores tracking against the twin's true poles, `stage.py` runs it and `figures.py`
draws it.
"""
