"""08_localize: global localization from pole descriptors (places, candidates, RANSAC poses, success)."""
