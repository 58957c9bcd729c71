"""The mesh-hierarchy builder of libdsnet's demo (src/demo/hierarchy.rs) in Python, for training
DSNet on a user's own topology (:mod:`dsnet.train`): the same farthest-point sampling with
geodesic distances, clusters, cluster graphs and 3-entry Shepard up-sampling, step for step (the
same ties, the same float32/float64 roundings), so that on the demo mesh it gives exactly the
demo dynamics' operators (tests/test_train.py checks this).

    h = build(vertices [V, 3], faces [F, 3], sizes=(V, 1723, 431, 108, 27))
    h.sizes, h.edges[l] [E_l, 2], h.upsample[l] = (indptr, indices, values)   # [V_l, V_{l+1}]

src/demo/hierarchy.rs documents the method. Pure Python + numpy: about a second per level of
the 6890-vertex SMPL mesh.
"""

from __future__ import annotations

import heapq
from typing import List, Sequence, Tuple

import numpy as np


def _neighbour_lists(n: int, edges: np.ndarray) -> List[List[int]]:
    adj: List[List[int]] = [[] for _ in range(n)]
    for a, b in edges.tolist():
        adj[a].append(b)
        adj[b].append(a)
    for lst in adj:
        lst.sort()
    return adj


def _distance(a: np.ndarray, b: np.ndarray) -> float:
    """As the Rust builder: the f32 difference, then f64 squares and square root."""
    d = (a - b).astype(np.float64)  # a, b float32: the subtraction is in f32
    return float(np.sqrt(d[0] * d[0] + d[1] * d[1] + d[2] * d[2]))


def triangle_edges(faces) -> np.ndarray:
    """Sorted unique undirected edges ``(min, max)`` of a triangle mesh, self loops dropped."""
    f = np.asarray(faces, dtype=np.int64).reshape(-1, 3)
    e = np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]])
    e = np.sort(e, axis=1)
    e = e[e[:, 0] != e[:, 1]]
    return np.unique(e, axis=0)


def _coarsen(positions: np.ndarray, edges: np.ndarray, target: int):
    n = len(positions)
    adj = _neighbour_lists(n, edges)
    lengths = [[_distance(positions[v], positions[u]) for u in adj[v]] for v in range(n)]
    inf = float("inf")
    dist = [inf] * n
    label = [-1] * n
    samples: List[int] = []
    farthest: List[Tuple[float, int]] = []  # (-distance, vertex): largest first, ties lowest index
    nxt = 0
    for k in range(target):
        samples.append(nxt)
        dist[nxt] = 0.0
        label[nxt] = k
        heap = [(0.0, nxt)]
        while heap:
            d, v = heapq.heappop(heap)
            if d > dist[v]:
                continue
            for u, length in zip(adj[v], lengths[v]):
                nd = d + length
                if nd < dist[u]:
                    dist[u] = nd
                    label[u] = k
                    heapq.heappush(heap, (nd, u))
                    heapq.heappush(farthest, (-nd, u))
        while farthest:
            negd, v = farthest[0]
            if dist[v] == -negd and negd != 0.0:
                break
            heapq.heappop(farthest)
        if not farthest:
            break
        nxt = farthest[0][1]
    lab = np.asarray(label, dtype=np.int64)
    ce = np.stack([lab[edges[:, 0]], lab[edges[:, 1]]], 1)
    ce = ce[ce[:, 0] != ce[:, 1]]
    ce = np.unique(np.sort(ce, axis=1), axis=0)
    return positions[samples], ce, lab


def _upsample(fine_pos: np.ndarray, coarse_pos: np.ndarray, coarse_edges: np.ndarray, cluster: np.ndarray):
    m = len(coarse_pos)
    adj = _neighbour_lists(m, coarse_edges)
    if len(coarse_edges):
        mean_edge = sum(_distance(coarse_pos[a], coarse_pos[b]) for a, b in coarse_edges.tolist()) / len(coarse_edges)
    else:
        mean_edge = 1.0
    eps = 1e-6 * max(mean_edge, 1e-12)
    mark = [-1] * m
    indptr, indices, values = [0], [], []
    for v, c in enumerate(cluster.tolist()):
        cand = [c]
        mark[c] = v
        ring_start, rings = 0, 0
        while (rings < 2 or len(cand) < 4) and ring_start < len(cand):
            ring_end = len(cand)
            for i in range(ring_start, ring_end):
                for u in adj[cand[i]]:
                    if mark[u] != v:
                        mark[u] = v
                        cand.append(u)
            ring_start = ring_end
            rings += 1
        p = fine_pos[v]
        ranked = sorted((_distance(p, coarse_pos[u]), u) for u in cand)

        def shepard(d):
            return 1.0 / (d * d + eps * eps)

        cutoff = shepard(ranked[3][0]) if len(ranked) > 3 else 0.0
        first = shepard(ranked[0][0])
        row = [(0, 0.0)] * 3
        for i, (d, u) in enumerate(ranked[:3]):
            row[i] = (u, max(shepard(d) - cutoff, 1e-6 * first))
        total = sum(w for _, w in row)
        row.sort(key=lambda r: r[0])
        w32 = [np.float32(w / total) for _, w in row]
        largest = max(range(3), key=lambda i: (w32[i], i))  # Rust's max_by: the last of equals
        rest = np.float32(0.0)
        for i in range(3):
            if i != largest:
                rest = np.float32(rest + w32[i])
        w32[largest] = np.float32(np.float32(1.0) - rest)
        for (u, _), w in zip(row, w32):
            indices.append(u)
            values.append(w)
        indptr.append(len(indices))
    return np.asarray(indptr, np.int64), np.asarray(indices, np.int64), np.asarray(values, np.float32)


def _count_components(n: int, edges: np.ndarray) -> int:
    adj = _neighbour_lists(n, edges)
    seen = [False] * n
    count = 0
    for start in range(n):
        if seen[start]:
            continue
        count += 1
        seen[start] = True
        stack = [start]
        while stack:
            for u in adj[stack.pop()]:
                if not seen[u]:
                    seen[u] = True
                    stack.append(u)
    return count


def build(vertices, faces, sizes: Sequence[int]):
    """The :class:`dsnet.train.Hierarchy` of a mesh with the vertex counts ``sizes`` (``sizes[0]``
    the mesh's, strictly decreasing, the last at least 3; the mesh must be connected)."""
    from .train import Hierarchy

    pos = np.ascontiguousarray(np.asarray(vertices, dtype=np.float32).reshape(-1, 3))
    n = len(pos)
    sizes = [int(s) for s in sizes]
    if len(sizes) < 2 or sizes[0] != n or any(b >= a for a, b in zip(sizes, sizes[1:])) or sizes[-1] < 3:
        raise ValueError(f"mesh hierarchy: sizes {sizes} must start at the mesh's {n} vertices and decrease strictly down to at least 3")
    if not np.all(np.isfinite(pos)):
        raise ValueError("mesh hierarchy: vertex positions must be finite")
    edges = triangle_edges(faces)
    if edges.size and edges.max() >= n:
        raise ValueError(f"mesh hierarchy: a face refers to a vertex outside 0..{n}")
    components = _count_components(n, edges)
    if components != 1:
        raise ValueError(f"mesh hierarchy: the mesh's graph has {components} connected components, not 1")
    levels_pos, levels_edges, ups = [pos], [edges], []
    for target in sizes[1:]:
        cpos, cedges, cluster = _coarsen(levels_pos[-1], levels_edges[-1], target)
        ups.append(_upsample(levels_pos[-1], cpos, cedges, cluster))
        levels_pos.append(cpos)
        levels_edges.append(cedges)
    return Hierarchy(sizes=sizes, edges=levels_edges, upsample=ups)
