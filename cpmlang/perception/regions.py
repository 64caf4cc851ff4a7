"""Connected regions of a point set: points closer than a radius belong to one region.

One implementation for the raw-cloud pipeline (objects on a table) and the segmenter's
post-processing (a tool's one head and one tip).
"""

from __future__ import annotations

import numpy as np

CHUNK_POINTS = 4096  # points whose neighbour pairs are held at once (bounds the memory)


def radius_components(points: np.ndarray, radius: float, chunk: int = CHUNK_POINTS) -> np.ndarray:
    """Region label (N,) int of each point (N, 3): connected components of the graph linking
    points closer than ``radius``, numbered in the order of each region's first point.

    Memory is bounded: the neighbour pairs of ``chunk`` points (taken in the k-d tree's leaf
    order, so each chunk is one compact region of space) are found at a time and merged into
    the regions so far, instead of every pair of a dense cloud at once (a million points 2 mm
    apart have ~10^8 pairs within 1.2 cm).
    """
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components
    from scipy.spatial import cKDTree

    points = np.asarray(points, np.float64)
    count = len(points)
    if count == 0:
        return np.zeros(0, np.int32)
    tree = cKDTree(points)
    # label[k]: the smallest index of the region of point k found so far.
    label = np.arange(count)
    lookup = np.arange(count)
    for start in range(0, count, chunk):
        block = tree.indices[start : start + chunk]
        pairs = cKDTree(points[block]).sparse_distance_matrix(tree, radius, output_type="ndarray")
        a, b = label[block[pairs["i"]]], label[pairs["j"]]
        join = a != b
        if not join.any():
            continue
        a, b = a[join], b[join]
        nodes, local = np.unique(np.concatenate([a, b]), return_inverse=True)
        half = len(a)
        graph = coo_matrix((np.ones(half, np.int8), (local[:half], local[half:])), shape=(len(nodes), len(nodes)))
        _, region = connected_components(graph, directed=False)
        # Regions are numbered from their smallest node, and nodes are sorted: the first node of
        # each region is its smallest index.
        _, first = np.unique(region, return_index=True)
        lookup[nodes] = nodes[first][region]
        label = lookup[label]
        lookup[nodes] = nodes
    return np.unique(label, return_inverse=True)[1].reshape(-1).astype(np.int32)
