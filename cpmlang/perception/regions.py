"""Connected regions of a point set: points closer than a radius belong to one region.

One implementation for the raw-cloud pipeline (objects on a table) and the segmenter's
post-processing (a tool's one head and one tip).
"""

from __future__ import annotations

import numpy as np


def radius_components(points: np.ndarray, radius: float) -> np.ndarray:
    """Region label (N,) int of each point (N, 3): connected components of the graph linking
    points closer than ``radius``."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components
    from scipy.spatial import cKDTree

    pairs = cKDTree(points).query_pairs(radius, output_type="ndarray")
    graph = coo_matrix((np.ones(len(pairs)), (pairs[:, 0], pairs[:, 1])), shape=(len(points), len(points)))
    return connected_components(graph, directed=False)[1]
