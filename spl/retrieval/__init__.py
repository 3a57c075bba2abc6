"""The retrieval protocol and its statistics: database/query draws, ranks and Recall@K
(`protocol`), paired statistics with the hierarchical bootstrap and McNemar (`paired`).
"""
