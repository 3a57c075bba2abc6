"""Stage 06_range_analysis: the paper's database/query retrieval, Recall@K overall and by range.

The protocol (draws, ranks) is spl/retrieval/protocol.py, the statistics spl/retrieval/paired.py, every method's
descriptors spl/descriptors/; here `summary.py` makes the recall and paired tables, `grid.py` the
query sets by point count and the range x point-count grid, `tables.py` formats the tables beside
the paper's, `stage.py` runs it and `figures.py` draws it.
"""
