//! A mesh hierarchy for a CoMA-style decoder, built from a triangle mesh: the vertex positions and
//! graph of every level, the up-sampling matrices between consecutive levels and the scaled
//! Laplacians `L~ = -D^-1/2 A D^-1/2` of the Chebyshev convolutions.
//!
//! CoMA decimates with quadric edge collapse; this builder does something simpler, robust and
//! fast (a few milliseconds for the 6890-vertex SMPL mesh), and documented here:
//!
//! - **Vertices of a coarser level** are chosen from the finer level by farthest-point sampling
//!   with geodesic distances along the finer graph (edge lengths are Euclidean): the first
//!   sample is vertex 0, each next one the vertex farthest from all samples so far (ties: lowest
//!   index), found with an incremental multi-source Dijkstra. A coarse vertex keeps the position
//!   of its sample, so every level's vertices are a subset of the full mesh's, and its index is
//!   its sampling order. Sizes are exactly the targets.
//! - **Clusters**: every finer vertex belongs to the sample it is geodesically nearest to (the
//!   Dijkstra's labels). **Coarse edges** join two clusters that a finer edge joins. A path of the
//!   finer graph maps to a walk of the coarser one, so a connected mesh gives connected levels.
//! - **Up-sampling** `U_l` `[V_l, V_{l+1}]` has exactly 3 entries per row, summing to 1: the
//!   three coarse vertices nearest (Euclidean) to the fine vertex among its cluster's coarse
//!   graph neighbourhood (2 rings, widened until it has 4 candidates), weighted by a modified
//!   Shepard rule `w_i = 1/(d_i² + eps²) - 1/(d_4² + eps²)` (`d_4` the fourth candidate's
//!   distance, `eps` 1e-6 of the mean coarse edge length), which goes to zero as the third and
//!   fourth candidates swap, so the interpolation is continuous; a fine vertex that is itself a
//!   sample gets all weight but about 1e-6 on itself. The
//!   coarse graph's neighbourhood rather than plain nearest neighbours keeps an arm's vertices
//!   from being interpolated from the torso next to it.
//! - **Laplacians** follow the research code: unweighted adjacency without self loops,
//!   `L~ = -D^-1/2 A D^-1/2` (spectrum in `[-1, 1]`), rows sorted by column; a graph can be
//!   embedded in a larger operator whose other rows are empty ([`scaled_laplacian`]).

use crate::error::{Error, Result};
use crate::kernels::Csr;
use std::cmp::Reverse;
use std::collections::BinaryHeap;

/// One level of a [`MeshHierarchy`].
#[derive(Clone, Debug, PartialEq)]
pub struct MeshLevel {
    /// Vertex positions `[V_l]`.
    pub positions: Vec<[f32; 3]>,
    /// Undirected edges `(a, b)`, `a < b`, sorted and unique, no self loops.
    pub edges: Vec<(u32, u32)>,
    /// For a coarse level (l >= 1): the index in level `l - 1` of each vertex's sample; empty for
    /// level 0.
    pub sample_of: Vec<u32>,
    /// For a coarse level (l >= 1): the cluster (vertex of this level) of each vertex of level
    /// `l - 1`; empty for level 0.
    pub cluster_of_finer: Vec<u32>,
}

impl MeshLevel {
    /// Vertex count of the level.
    pub fn num_vertices(&self) -> usize {
        self.positions.len()
    }
}

/// The levels of a mesh hierarchy, finest (the input mesh) first, and the up-sampling matrices
/// between them: `upsample[l]` maps level `l + 1` to level `l`.
#[derive(Clone, Debug, PartialEq)]
pub struct MeshHierarchy {
    /// Levels, finest first; level 0 is the input mesh's graph.
    pub levels: Vec<MeshLevel>,
    /// `upsample[l]` is `[V_l, V_{l+1}]` with 3 entries per row summing to 1.
    pub upsample: Vec<Csr>,
}

impl MeshHierarchy {
    /// Builds the hierarchy of the mesh `positions` (`[V, 3]` flattened) and `triangles` with the
    /// vertex counts `sizes` (`sizes[0] == V`, strictly decreasing, the last at least 3). The
    /// mesh's graph must be connected. Errors name the problem; nothing panics on bad input.
    pub fn build(positions: &[f32], triangles: &[[u32; 3]], sizes: &[usize]) -> Result<Self> {
        let bad = |m: String| Err(Error::InvalidArgument(format!("mesh hierarchy: {m}")));
        if !positions.len().is_multiple_of(3) {
            return bad(format!("{} position values are not a multiple of 3", positions.len()));
        }
        let n = positions.len() / 3;
        if sizes.len() < 2 {
            return bad(format!("needs at least 2 level sizes, got {sizes:?}"));
        }
        if sizes[0] != n {
            return bad(format!("level 0 must have the mesh's {n} vertices, sizes are {sizes:?}"));
        }
        if sizes.windows(2).any(|w| w[1] >= w[0]) || *sizes.last().unwrap_or(&0) < 3 {
            return bad(format!("sizes {sizes:?} must decrease strictly down to at least 3"));
        }
        if n > u32::MAX as usize / 2 {
            return bad(format!("{n} vertices are too many"));
        }
        if let Some(i) = positions.iter().position(|p| !p.is_finite()) {
            return bad(format!("position value {i} is not finite"));
        }
        if let Some(t) = triangles.iter().position(|t| t.iter().any(|&i| i as usize >= n)) {
            return bad(format!("triangle {t} refers to a vertex outside 0..{n}"));
        }
        let pos: Vec<[f32; 3]> = positions.chunks_exact(3).map(|p| [p[0], p[1], p[2]]).collect();
        let edges = triangle_edges(triangles);
        let components = count_components(n, &edges);
        if components != 1 {
            return bad(format!("the mesh's graph has {components} connected components, not 1"));
        }
        let mut levels =
            vec![MeshLevel { positions: pos, edges, sample_of: vec![], cluster_of_finer: vec![] }];
        let mut upsample = Vec::with_capacity(sizes.len() - 1);
        for &target in &sizes[1..] {
            let fine = levels.last().expect("level 0 exists");
            let coarse = coarsen(fine, target);
            upsample.push(upsample_matrix(fine, &coarse));
            levels.push(coarse);
        }
        Ok(MeshHierarchy { levels, upsample })
    }

    /// Vertex count of every level, finest first.
    pub fn sizes(&self) -> Vec<usize> {
        self.levels.iter().map(MeshLevel::num_vertices).collect()
    }

    /// The scaled Laplacian `L~ = -D^-1/2 A D^-1/2` of level `level`, `[V_l, V_l]`.
    ///
    /// # Panics
    /// If `level` is out of range.
    pub fn laplacian(&self, level: usize) -> Csr {
        let l = &self.levels[level];
        scaled_laplacian(l.num_vertices(), l.num_vertices(), &l.edges)
            .expect("a level's edges are in range")
    }
}

/// The sorted, unique undirected edges `(min, max)` of a triangle mesh
/// ([`crate::body::fingerprint::edges`]), self loops (degenerate triangles) dropped.
pub fn triangle_edges(triangles: &[[u32; 3]]) -> Vec<(u32, u32)> {
    let mut e = crate::body::fingerprint::edges(triangles);
    e.retain(|(a, b)| a != b);
    e
}

/// The research code's scaled Laplacian `L~ = -D^-1/2 A D^-1/2` of the graph of `num_vertices`
/// vertices with the undirected `edges` (any order and multiplicity; self loops dropped),
/// embedded in a `[size, size]` operator (`size >= num_vertices`; the other rows and columns are
/// empty, as for the research code's last ChebConv). Columns are sorted within each row.
pub fn scaled_laplacian(num_vertices: usize, size: usize, edges: &[(u32, u32)]) -> Result<Csr> {
    if size < num_vertices || size > u32::MAX as usize {
        return Err(Error::InvalidArgument(format!(
            "laplacian: {num_vertices} vertices cannot be embedded in a [{size}, {size}] operator"
        )));
    }
    if let Some(&(a, b)) = edges.iter().find(|&&(a, b)| a.max(b) as usize >= num_vertices) {
        return Err(Error::InvalidArgument(format!(
            "laplacian: edge ({a}, {b}) refers to a vertex outside 0..{num_vertices}"
        )));
    }
    let mut unique: Vec<(u32, u32)> =
        edges.iter().filter(|(a, b)| a != b).map(|&(a, b)| (a.min(b), a.max(b))).collect();
    unique.sort_unstable();
    unique.dedup();
    let (offsets, adjacency) = neighbour_lists(size, &unique);
    let degree: Vec<f64> = offsets.windows(2).map(|w| (w[1] - w[0]) as f64).collect();
    let mut values = Vec::with_capacity(adjacency.len());
    for v in 0..size {
        for &u in &adjacency[offsets[v] as usize..offsets[v + 1] as usize] {
            values.push((-1.0 / (degree[v] * degree[u as usize]).sqrt()) as f32);
        }
    }
    Ok(Csr { rows: size, cols: size, indptr: offsets, indices: adjacency, values })
}

/// Number of connected components of the graph of `n` vertices with undirected `edges`.
pub fn count_components(n: usize, edges: &[(u32, u32)]) -> usize {
    let (offsets, adjacency) = neighbour_lists(n, edges);
    let mut seen = vec![false; n];
    let mut stack = Vec::new();
    let mut components = 0;
    for start in 0..n {
        if seen[start] {
            continue;
        }
        components += 1;
        seen[start] = true;
        stack.push(start);
        while let Some(v) = stack.pop() {
            for &u in &adjacency[offsets[v] as usize..offsets[v + 1] as usize] {
                if !seen[u as usize] {
                    seen[u as usize] = true;
                    stack.push(u as usize);
                }
            }
        }
    }
    components
}

/// Neighbour lists (CSR without values) of `n` vertices from unique undirected edges; each list
/// is sorted ascending.
fn neighbour_lists(n: usize, edges: &[(u32, u32)]) -> (Vec<u32>, Vec<u32>) {
    let mut count = vec![0u32; n + 1];
    for &(a, b) in edges {
        count[a as usize + 1] += 1;
        count[b as usize + 1] += 1;
    }
    for i in 0..n {
        count[i + 1] += count[i];
    }
    let mut fill = count.clone();
    let mut adjacency = vec![0u32; 2 * edges.len()];
    for &(a, b) in edges {
        adjacency[fill[a as usize] as usize] = b;
        fill[a as usize] += 1;
        adjacency[fill[b as usize] as usize] = a;
        fill[b as usize] += 1;
    }
    for v in 0..n {
        adjacency[count[v] as usize..count[v + 1] as usize].sort_unstable();
    }
    (count, adjacency)
}

fn distance(a: [f32; 3], b: [f32; 3]) -> f64 {
    let d = [a[0] - b[0], a[1] - b[1], a[2] - b[2]].map(f64::from);
    (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt()
}

/// Farthest-point sampling of `target` vertices of `fine` with geodesic distances, their clusters
/// and the cluster graph (see the module documentation).
fn coarsen(fine: &MeshLevel, target: usize) -> MeshLevel {
    let n = fine.num_vertices();
    let (offsets, adjacency) = neighbour_lists(n, &fine.edges);
    let mut lengths = vec![0.0f64; adjacency.len()];
    for v in 0..n {
        for e in offsets[v] as usize..offsets[v + 1] as usize {
            lengths[e] = distance(fine.positions[v], fine.positions[adjacency[e] as usize]);
        }
    }
    let mut dist = vec![f64::INFINITY; n];
    let mut label = vec![u32::MAX; n];
    let mut samples: Vec<u32> = Vec::with_capacity(target);
    let mut heap: BinaryHeap<Reverse<(u64, u32)>> = BinaryHeap::new();
    // Every distance ever assigned, largest first (ties: lowest index); entries whose vertex has
    // since come nearer to a sample are stale and skipped. Distances only decrease.
    let mut farthest: BinaryHeap<(u64, Reverse<u32>)> = BinaryHeap::new();
    let mut next = 0usize;
    for k in 0..target {
        samples.push(next as u32);
        dist[next] = 0.0;
        label[next] = k as u32;
        heap.push(Reverse((0f64.to_bits(), next as u32)));
        // Incremental Dijkstra: only vertices now nearer to the new sample change.
        while let Some(Reverse((bits, v))) = heap.pop() {
            let d = f64::from_bits(bits);
            let v = v as usize;
            if d > dist[v] {
                continue;
            }
            for e in offsets[v] as usize..offsets[v + 1] as usize {
                let u = adjacency[e] as usize;
                let nd = d + lengths[e];
                if nd < dist[u] {
                    dist[u] = nd;
                    label[u] = k as u32;
                    heap.push(Reverse((nd.to_bits(), u as u32)));
                    farthest.push((nd.to_bits(), Reverse(u as u32)));
                }
            }
        }
        // The farthest vertex from all samples (lowest index on ties).
        while let Some(&(bits, Reverse(v))) = farthest.peek() {
            if dist[v as usize].to_bits() == bits && bits != 0 {
                break;
            }
            farthest.pop();
        }
        match farthest.peek() {
            Some(&(_, Reverse(v))) => next = v as usize,
            None => break, // every vertex is a sample (target == n)
        }
    }
    let mut edges: Vec<(u32, u32)> = fine
        .edges
        .iter()
        .map(|&(a, b)| (label[a as usize], label[b as usize]))
        .filter(|(a, b)| a != b)
        .map(|(a, b)| (a.min(b), a.max(b)))
        .collect();
    edges.sort_unstable();
    edges.dedup();
    MeshLevel {
        positions: samples.iter().map(|&s| fine.positions[s as usize]).collect(),
        edges,
        sample_of: samples,
        cluster_of_finer: label,
    }
}

/// The up-sampling matrix `[V_fine, V_coarse]` (see the module documentation).
fn upsample_matrix(fine: &MeshLevel, coarse: &MeshLevel) -> Csr {
    let m = coarse.num_vertices();
    let (offsets, adjacency) = neighbour_lists(m, &coarse.edges);
    let mean_edge = if coarse.edges.is_empty() {
        1.0
    } else {
        coarse
            .edges
            .iter()
            .map(|&(a, b)| distance(coarse.positions[a as usize], coarse.positions[b as usize]))
            .sum::<f64>()
            / coarse.edges.len() as f64
    };
    let eps = 1e-6 * mean_edge.max(1e-12);
    let mut mark = vec![u32::MAX; m];
    let mut candidates: Vec<u32> = Vec::new();
    let mut ranked: Vec<(f64, u32)> = Vec::new();
    let mut indptr = Vec::with_capacity(fine.num_vertices() + 1);
    let mut indices = Vec::with_capacity(3 * fine.num_vertices());
    let mut values = Vec::with_capacity(3 * fine.num_vertices());
    indptr.push(0u32);
    for (v, &c) in coarse.cluster_of_finer.iter().enumerate() {
        // Breadth-first rings around the cluster: at least 2 rings, at least 4 candidates.
        candidates.clear();
        candidates.push(c);
        mark[c as usize] = v as u32;
        let (mut ring_start, mut rings) = (0usize, 0usize);
        while (rings < 2 || candidates.len() < 4) && ring_start < candidates.len() {
            let ring_end = candidates.len();
            for i in ring_start..ring_end {
                let w = candidates[i] as usize;
                for &u in &adjacency[offsets[w] as usize..offsets[w + 1] as usize] {
                    if mark[u as usize] != v as u32 {
                        mark[u as usize] = v as u32;
                        candidates.push(u);
                    }
                }
            }
            ring_start = ring_end;
            rings += 1;
        }
        let p = fine.positions[v];
        ranked.clear();
        ranked.extend(candidates.iter().map(|&u| (distance(p, coarse.positions[u as usize]), u)));
        ranked.sort_unstable_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
        let shepard = |d: f64| 1.0 / (d * d + eps * eps);
        let cutoff = ranked.get(3).map_or(0.0, |&(d, _)| shepard(d));
        let first = shepard(ranked[0].0);
        let mut row: [(u32, f64); 3] = [(0, 0.0); 3];
        for (slot, &(d, u)) in row.iter_mut().zip(&ranked) {
            *slot = (u, (shepard(d) - cutoff).max(1e-6 * first));
        }
        let total: f64 = row.iter().map(|r| r.1).sum();
        row.sort_unstable_by_key(|r| r.0);
        let mut w32: Vec<f32> = row.iter().map(|r| (r.1 / total) as f32).collect();
        // Put the f32 rounding of the sum on the largest weight so the row sums to 1.
        let largest = (0..3).max_by(|&a, &b| w32[a].total_cmp(&w32[b])).unwrap_or(0);
        let rest: f32 = (0..3).filter(|&i| i != largest).map(|i| w32[i]).sum();
        w32[largest] = 1.0 - rest;
        for (r, w) in row.iter().zip(w32) {
            indices.push(r.0);
            values.push(w);
        }
        indptr.push(indices.len() as u32);
    }
    Csr { rows: fine.num_vertices(), cols: m, indptr, indices, values }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A flat `nx` x `ny` grid of vertices, two triangles per cell.
    fn grid(nx: usize, ny: usize) -> (Vec<f32>, Vec<[u32; 3]>) {
        let mut p = Vec::new();
        for j in 0..ny {
            for i in 0..nx {
                p.extend_from_slice(&[i as f32 * 0.1, j as f32 * 0.1, 0.0]);
            }
        }
        let mut t = Vec::new();
        let id = |i: usize, j: usize| (j * nx + i) as u32;
        for j in 0..ny - 1 {
            for i in 0..nx - 1 {
                t.push([id(i, j), id(i + 1, j), id(i + 1, j + 1)]);
                t.push([id(i, j), id(i + 1, j + 1), id(i, j + 1)]);
            }
        }
        (p, t)
    }

    #[test]
    fn grid_hierarchy_sizes_and_rows() {
        let (p, t) = grid(12, 10);
        let h = MeshHierarchy::build(&p, &t, &[120, 30, 8, 3]).unwrap();
        assert_eq!(h.sizes(), vec![120, 30, 8, 3]);
        for (l, u) in h.upsample.iter().enumerate() {
            assert_eq!((u.rows, u.cols), (h.sizes()[l], h.sizes()[l + 1]));
            for r in 0..u.rows {
                let (c, v) = u.row(r);
                assert_eq!(c.len(), 3);
                assert!((v.iter().sum::<f32>() - 1.0).abs() < 1e-6);
            }
        }
        for l in &h.levels {
            assert_eq!(count_components(l.num_vertices(), &l.edges), 1);
        }
    }

    #[test]
    fn bad_input_is_an_error() {
        let (p, t) = grid(4, 4);
        assert!(MeshHierarchy::build(&p, &t, &[16]).is_err());
        assert!(MeshHierarchy::build(&p, &t, &[15, 4]).is_err());
        assert!(MeshHierarchy::build(&p, &t, &[16, 16]).is_err());
        assert!(MeshHierarchy::build(&p, &t, &[16, 2]).is_err());
        assert!(MeshHierarchy::build(&p[..47], &t, &[16, 4]).is_err());
        let mut nan = p.clone();
        nan[5] = f32::NAN;
        assert!(MeshHierarchy::build(&nan, &t, &[16, 4]).is_err());
        let mut out = t.clone();
        out[0][1] = 16;
        assert!(MeshHierarchy::build(&p, &out, &[16, 4]).is_err());
        // Two separate grids: disconnected.
        let mut p2 = p.clone();
        p2.extend(p.iter().map(|x| x + 5.0));
        let mut t2 = t.clone();
        t2.extend(t.iter().map(|tr| tr.map(|i| i + 16)));
        let e = MeshHierarchy::build(&p2, &t2, &[32, 4]).unwrap_err();
        assert!(e.to_string().contains("2 connected components"), "{e}");
    }

    #[test]
    fn embedded_laplacian() {
        let l = scaled_laplacian(3, 5, &[(0, 1), (1, 2), (2, 1), (0, 0)]).unwrap();
        assert_eq!(l.indptr, vec![0, 1, 3, 4, 4, 4]);
        assert_eq!(l.indices, vec![1, 0, 2, 1]);
        let s = -1.0 / 2f32.sqrt();
        assert_eq!(l.values, vec![s, s, s, s]);
        assert!(scaled_laplacian(3, 2, &[]).is_err());
        assert!(scaled_laplacian(3, 3, &[(0, 3)]).is_err());
    }
}
