"""Stage 06_range_analysis: the paper's database/query retrieval, Recall@K overall and by range.

`protocol.py` draws databases and queries and computes ranks and statistics, `methods.py`
finds each method's embeddings, `tables.py` formats the tables beside the paper's,
`stage.py` runs it and `figures.py` draws it.
"""
