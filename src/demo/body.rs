//! The embedded demo body: a procedurally generated SMPL-like body, built in code from a fixed seed,
//! so that examples, tests and benchmarks run without the licensed SMPL files.
//!
//! It has SMPL's sizes and structure: 24 joints with SMPL's tree and joint names, 6890 vertices,
//! 13776 counter-clockwise triangles forming a closed genus-0 surface (a sphere triangulation of
//! 123 rings of 56 vertices plus two poles, morphed into a standing human shape about 1.70 m
//! tall, y-up, facing +z, arms hanging slightly apart), at most 4 skinning influences per vertex,
//! a sparse joint regressor (each joint is the mean of a band of surface vertices around it),
//! 10 smooth shape directions (height, girth, belly, shoulders, leg length, hips, arm length,
//! head, chest, one seeded smooth field) and 207 dense pose blend shape rows (every entry
//! non-zero, as in SMPL, so that timings on it mean what they would on SMPL).
//!
//! The numbers are not SMPL's (the arms hang down instead of SMPL's T-pose, and the blend shapes
//! are synthetic); they are deterministic: every build gives the same bytes.

use super::cache::{Lease, Shared};
use super::rng::SplitMix64;
use crate::body::{BodyModel, Family, SMPL_JOINT_NAMES, SMPL_PARENTS};
use crate::kernels::{Csr, Weights};

/// The seed of the demo body's pseudo-random numbers.
pub const DEMO_SEED: u64 = 0x0d5e_7de0_b0d1_0001;
/// Number of vertices (as SMPL).
pub const DEMO_VERTICES: usize = 6890;
/// Number of triangles (as SMPL).
pub const DEMO_TRIANGLES: usize = 13776;
/// Number of shape directions.
pub const DEMO_BETAS: usize = 10;

const RINGS: usize = 123;
const SEGMENTS: usize = 56;
const DISK_RINGS: usize = 6;
const HEIGHT: f64 = 1.70;

/// Where each joint should be (x, y, z) and the radius of the band of vertices that regresses it.
const JOINT_TARGETS: [([f64; 3], f64); 24] = [
    ([0.0, 0.93, 0.0], 0.20),     // pelvis
    ([0.09, 0.86, 0.0], 0.10),    // left_hip
    ([-0.09, 0.86, 0.0], 0.10),   // right_hip
    ([0.0, 1.04, -0.01], 0.20),   // spine1
    ([0.10, 0.48, 0.01], 0.075),  // left_knee
    ([-0.10, 0.48, 0.01], 0.075), // right_knee
    ([0.0, 1.17, 0.0], 0.20),     // spine2
    ([0.11, 0.08, -0.01], 0.06),  // left_ankle
    ([-0.11, 0.08, -0.01], 0.06), // right_ankle
    ([0.0, 1.24, 0.01], 0.20),    // spine3
    ([0.115, 0.03, 0.08], 0.07),  // left_foot
    ([-0.115, 0.03, 0.08], 0.07), // right_foot
    ([0.0, 1.46, -0.005], 0.07),  // neck
    ([0.07, 1.37, 0.0], 0.10),    // left_collar
    ([-0.07, 1.37, 0.0], 0.10),   // right_collar
    ([0.0, 1.56, 0.01], 0.11),    // head
    ([0.185, 1.39, -0.01], 0.07), // left_shoulder
    ([-0.185, 1.39, -0.01], 0.07),
    ([0.25, 1.13, -0.01], 0.055), // left_elbow
    ([-0.25, 1.13, -0.01], 0.055),
    ([0.30, 0.88, 0.0], 0.045), // left_wrist
    ([-0.30, 0.88, 0.0], 0.045),
    ([0.315, 0.80, 0.0], 0.045), // left_hand
    ([-0.315, 0.80, 0.0], 0.045),
];

/// A capsule-like body part: a segment from `a` to `b` (x, y, z) with radii `ra`, `rb`.
struct Part {
    a: [f64; 3],
    b: [f64; 3],
    ra: f64,
    rb: f64,
}

const fn part(a: [f64; 3], b: [f64; 3], ra: f64, rb: f64) -> Part {
    Part { a, b, ra, rb }
}

/// The left half of the body (parts with x > 0 are mirrored) plus the midline parts.
const PARTS: [Part; 13] = [
    part([0.07, 0.84, 0.0], [0.07, 1.00, 0.0], 0.105, 0.10), // hips
    part([0.055, 0.98, 0.0], [0.06, 1.22, 0.0], 0.095, 0.10), // abdomen
    part([0.06, 1.20, 0.01], [0.07, 1.38, 0.0], 0.105, 0.095), // chest
    part([0.15, 1.37, -0.01], [0.17, 1.40, -0.01], 0.06, 0.055), // shoulder
    part([0.0, 1.36, -0.005], [0.0, 1.50, 0.0], 0.055, 0.05), // neck
    part([0.0, 1.53, 0.01], [0.0, 1.60, 0.01], 0.10, 0.10),  // head
    part([0.19, 1.40, -0.01], [0.25, 1.13, -0.01], 0.05, 0.04), // upper arm
    part([0.25, 1.13, -0.01], [0.30, 0.88, 0.0], 0.04, 0.032), // forearm
    part([0.30, 0.88, 0.0], [0.32, 0.74, 0.0], 0.04, 0.033), // hand
    part([0.09, 0.86, 0.0], [0.10, 0.48, 0.01], 0.085, 0.055), // thigh
    part([0.10, 0.48, 0.01], [0.11, 0.09, -0.01], 0.055, 0.04), // calf
    part([0.11, 0.0, -0.02], [0.11, 0.07, -0.02], 0.045, 0.04), // heel
    part([0.12, 0.0, 0.10], [0.12, 0.05, 0.09], 0.042, 0.04), // toes
];

/// Horizontal cross-section (center x, z and radius) of a part at height `y`, if it reaches it.
fn cross_section(p: &Part, mirror: f64, y: f64) -> Option<(f64, f64, f64)> {
    let (a, b) =
        if p.a[1] <= p.b[1] { ((p.a, p.ra), (p.b, p.rb)) } else { ((p.b, p.rb), (p.a, p.ra)) };
    let (c, r) = if y < a.0[1] {
        let dy = a.0[1] - y;
        (a.0, (a.1 * a.1 - dy * dy).max(0.0).sqrt())
    } else if y > b.0[1] {
        let dy = y - b.0[1];
        (b.0, (b.1 * b.1 - dy * dy).max(0.0).sqrt())
    } else {
        let t = if b.0[1] > a.0[1] { (y - a.0[1]) / (b.0[1] - a.0[1]) } else { 0.5 };
        let c = [a.0[0] + t * (b.0[0] - a.0[0]), y, a.0[2] + t * (b.0[2] - a.0[2])];
        (c, a.1 + t * (b.1 - a.1))
    };
    (r > 0.0).then_some((mirror * c[0], c[2], r))
}

/// The body's outline at height `y` as a radius per ring direction (polar around the y axis):
/// the farthest crossing of each ray with any part's cross-section, at least a thin bridge.
fn ring_radii(y: f64, out: &mut [f64; SEGMENTS]) {
    let mut raw = [0.0f64; SEGMENTS];
    for (s, r) in raw.iter_mut().enumerate() {
        let phi = 2.0 * std::f64::consts::PI * s as f64 / SEGMENTS as f64;
        let (dx, dz) = (phi.cos(), phi.sin());
        let mut best = 0.012f64;
        for p in &PARTS {
            let mirrors: &[f64] =
                if p.a[0] == 0.0 && p.b[0] == 0.0 { &[1.0] } else { &[1.0, -1.0] };
            for &m in mirrors {
                if let Some((cx, cz, rad)) = cross_section(p, m, y) {
                    let dc = dx * cx + dz * cz;
                    let disc = rad * rad - (cx * cx + cz * cz - dc * dc);
                    if disc >= 0.0 {
                        best = best.max(dc + disc.sqrt());
                    }
                }
            }
        }
        *r = best;
    }
    // Soften the steps where a ray stops meeting a lobe.
    for s in 0..SEGMENTS {
        let at = |k: isize| raw[((s as isize + k).rem_euclid(SEGMENTS as isize)) as usize];
        out[s] = (at(-2) + 2.0 * at(-1) + 3.0 * at(0) + 2.0 * at(1) + at(2)) / 9.0;
    }
}

fn template_and_triangles() -> (Vec<f64>, Vec<[u32; 3]>) {
    let mut pos = Vec::with_capacity(3 * DEMO_VERTICES);
    pos.extend_from_slice(&[0.0, 0.0, 0.0]); // bottom pole
    let side_rings = RINGS - DISK_RINGS;
    let mut radii = [0.0f64; SEGMENTS];
    ring_radii(0.02, &mut radii);
    let sole = radii;
    for i in 0..RINGS {
        let (y, scale) = if i < DISK_RINGS {
            (0.0, (i + 1) as f64 / (DISK_RINGS + 1) as f64)
        } else {
            let k = i - DISK_RINGS;
            (HEIGHT * (k as f64 + 0.5) / side_rings as f64, 1.0)
        };
        if i < DISK_RINGS {
            radii = sole;
        } else {
            ring_radii(y.max(0.02), &mut radii);
        }
        for (s, r) in radii.iter().enumerate() {
            let phi = 2.0 * std::f64::consts::PI * s as f64 / SEGMENTS as f64;
            pos.extend_from_slice(&[scale * r * phi.cos(), y, scale * r * phi.sin()]);
        }
    }
    pos.extend_from_slice(&[0.0, HEIGHT, 0.0]); // top pole
    let ring = |i: usize, s: usize| (1 + i * SEGMENTS + s % SEGMENTS) as u32;
    let top = (1 + RINGS * SEGMENTS) as u32;
    let mut tris = Vec::with_capacity(DEMO_TRIANGLES);
    for s in 0..SEGMENTS {
        tris.push([0, ring(0, s), ring(0, s + 1)]);
    }
    for i in 0..RINGS - 1 {
        for s in 0..SEGMENTS {
            let (a, b, c, d) = (ring(i, s), ring(i, s + 1), ring(i + 1, s), ring(i + 1, s + 1));
            tris.push([a, c, b]);
            tris.push([b, c, d]);
        }
    }
    for s in 0..SEGMENTS {
        tris.push([top, ring(RINGS - 1, s + 1), ring(RINGS - 1, s)]);
    }
    (pos, tris)
}

fn dist2(a: &[f64], b: &[f64]) -> f64 {
    (a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)
}

/// Each joint is the mean of the vertices in a thin height band around its target within its
/// radius horizontally (the 12 nearest vertices if the band is nearly empty).
fn joint_regressor(pos: &[f64]) -> Csr {
    let v = pos.len() / 3;
    let mut indptr = vec![0u32];
    let (mut indices, mut values) = (Vec::new(), Vec::new());
    for (target, radius) in JOINT_TARGETS.iter() {
        let mut chosen: Vec<u32> = (0..v)
            .filter(|&i| {
                let p = &pos[3 * i..3 * i + 3];
                (p[1] - target[1]).abs() < 0.03
                    && (p[0] - target[0]).powi(2) + (p[2] - target[2]).powi(2) < radius * radius
            })
            .map(|i| i as u32)
            .collect();
        if chosen.len() < 6 {
            let mut all: Vec<(f64, u32)> =
                (0..v).map(|i| (dist2(&pos[3 * i..3 * i + 3], target), i as u32)).collect();
            all.sort_by(|a, b| a.0.total_cmp(&b.0));
            chosen = all.iter().take(12).map(|x| x.1).collect();
            chosen.sort_unstable();
        }
        let w = 1.0 / chosen.len() as f32;
        values.extend(std::iter::repeat_n(w, chosen.len()));
        indices.extend(chosen);
        indptr.push(indices.len() as u32);
    }
    Csr { rows: 24, cols: v, indptr, indices, values }
}

fn regress(jr: &Csr, pos: &[f64]) -> Vec<[f64; 3]> {
    (0..jr.rows)
        .map(|j| {
            let (idx, w) = jr.row(j);
            let mut p = [0.0; 3];
            for (&i, &wi) in idx.iter().zip(w) {
                for k in 0..3 {
                    p[k] += wi as f64 * pos[3 * i as usize + k];
                }
            }
            p
        })
        .collect()
}

/// The bone of each joint: from the joint to the mean of its children (leaves: half the
/// parent's bone further on).
fn bones(joints: &[[f64; 3]]) -> Vec<([f64; 3], [f64; 3])> {
    (0..24)
        .map(|j| {
            let children: Vec<usize> = (0..24).filter(|&c| SMPL_PARENTS[c] == j as i32).collect();
            let a = joints[j];
            let b = if children.is_empty() {
                let p = joints[SMPL_PARENTS[j] as usize];
                [a[0] + 0.5 * (a[0] - p[0]), a[1] + 0.5 * (a[1] - p[1]), a[2] + 0.5 * (a[2] - p[2])]
            } else {
                let mut m = [0.0; 3];
                for &c in &children {
                    for k in 0..3 {
                        m[k] += joints[c][k] / children.len() as f64;
                    }
                }
                m
            };
            (a, b)
        })
        .collect()
}

fn segment_dist2(p: &[f64], a: &[f64; 3], b: &[f64; 3]) -> f64 {
    let ab = [b[0] - a[0], b[1] - a[1], b[2] - a[2]];
    let ap = [p[0] - a[0], p[1] - a[1], p[2] - a[2]];
    let l2 = ab[0] * ab[0] + ab[1] * ab[1] + ab[2] * ab[2];
    let t = if l2 > 0.0 {
        ((ap[0] * ab[0] + ap[1] * ab[1] + ap[2] * ab[2]) / l2).clamp(0.0, 1.0)
    } else {
        0.0
    };
    (0..3).map(|k| (ap[k] - t * ab[k]).powi(2)).sum()
}

/// Up to 4 influences per vertex, from the inverse fourth power of the distance to each bone.
fn skinning_weights(pos: &[f64], bones: &[([f64; 3], [f64; 3])]) -> Csr {
    let v = pos.len() / 3;
    let mut indptr = vec![0u32];
    let (mut indices, mut values) = (Vec::new(), Vec::new());
    for i in 0..v {
        let p = &pos[3 * i..3 * i + 3];
        let mut w: Vec<(f64, u32)> = bones
            .iter()
            .enumerate()
            .map(|(j, (a, b))| {
                let d2 = segment_dist2(p, a, b);
                (1.0 / (d2 + 1e-4).powi(2), j as u32)
            })
            .collect();
        w.sort_by(|a, b| b.0.total_cmp(&a.0));
        w.truncate(4);
        // Drop influences below 1% of the strongest, then normalize.
        let top = w[0].0;
        w.retain(|x| x.0 >= 0.01 * top);
        w.sort_by_key(|x| x.1);
        let sum: f64 = w.iter().map(|x| x.0).sum();
        for (wi, j) in w {
            indices.push(j);
            values.push((wi / sum) as f32);
        }
        indptr.push(indices.len() as u32);
    }
    Csr { rows: v, cols: 24, indptr, indices, values }
}

fn smoothstep(e0: f64, e1: f64, x: f64) -> f64 {
    let t = ((x - e0) / (e1 - e0)).clamp(0.0, 1.0);
    t * t * (3.0 - 2.0 * t)
}

fn gauss(x: f64, s: f64) -> f64 {
    (-0.5 * (x / s).powi(2)).exp()
}

/// Ten smooth shape directions, metres per unit coefficient, `[10, 3V]`.
fn shape_dirs(pos: &[f64], joints: &[[f64; 3]], rng: &mut SplitMix64) -> Vec<f32> {
    let v = pos.len() / 3;
    let mut out = vec![0.0f32; DEMO_BETAS * 3 * v];
    let head = joints[15];
    let phases: Vec<[f64; 4]> = (0..DEMO_BETAS)
        .map(|_| [rng.signed() * 3.0, rng.signed() * 3.0, rng.signed() * 3.0, rng.signed()])
        .collect();
    for i in 0..v {
        let p = [pos[3 * i], pos[3 * i + 1], pos[3 * i + 2]];
        let (x, y, z) = (p[0], p[1], p[2]);
        let limb = x.abs() > 0.17 && y > 0.7 && y < 1.42; // arms
                                                          // Girth: outwards from the body's local axis (the limb's or the torso's center).
        let axis_x = if limb {
            x.signum() * (0.19 + (1.40 - y) * 0.2)
        } else if y < 0.84 {
            x.signum() * 0.1
        } else {
            0.0
        };
        let radial = [x - axis_x, 0.0, z];
        let dirs: [[f64; 3]; DEMO_BETAS] = [
            [0.0, 0.06 * y, 0.0],                                                  // height
            [0.10 * radial[0], 0.0, 0.10 * radial[2]],                             // girth
            [0.0, 0.0, 0.05 * gauss(y - 1.02, 0.1) * (z.max(0.0) / 0.1).min(1.5)], // belly
            [0.06 * x * smoothstep(1.25, 1.40, y), 0.0, 0.0],                      // shoulders
            [0.0, 0.08 * (y.min(0.86) - 0.86) + 0.0, 0.0],                         // leg length
            [0.12 * x * gauss(y - 0.92, 0.08), 0.0, 0.0],                          // hips
            if limb {
                [0.05 * x.signum() * (1.40 - y) * 0.2, -0.08 * (1.40 - y), 0.0]
            } else {
                [0.0; 3]
            }, // arm length
            {
                let m = smoothstep(1.44, 1.52, y);
                [0.08 * m * (x - head[0]), 0.08 * m * (y - head[1]), 0.08 * m * (z - head[2])]
            }, // head size
            [0.0, 0.0, 0.08 * z * gauss(y - 1.27, 0.09)],                          // chest depth
            [0.0; 3],
        ];
        for (k, d) in dirs.iter().enumerate() {
            let ph = phases[k];
            // A seeded smooth field (small for the named directions, the whole of the last one).
            let amp = if k == DEMO_BETAS - 1 { 0.01 } else { 0.001 };
            let f = [
                (ph[0] + 4.0 * y + 2.0 * x).sin(),
                (ph[1] + 3.0 * x - 2.0 * z + y).sin(),
                (ph[2] + 5.0 * z + 1.5 * y).sin(),
            ];
            for c in 0..3 {
                out[k * 3 * v + 3 * i + c] = (d[c] + amp * f[c] * (0.5 + 0.5 * ph[3])) as f32;
            }
        }
    }
    out
}

/// 207 dense pose blend shape rows `[207, 3V]`: row p belongs to joint p / 9 + 1 and moves the
/// vertices near that joint (a few millimetres per unit of pose feature), with a tiny seeded
/// term elsewhere so that every entry is non-zero.
fn pose_dirs(pos: &[f64], joints: &[[f64; 3]], rng: &mut SplitMix64) -> Vec<f32> {
    let v = pos.len() / 3;
    let rows = 9 * 23;
    let mut falloff = vec![0.0f64; 23 * v];
    for j in 1..24 {
        for i in 0..v {
            falloff[(j - 1) * v + i] =
                gauss(dist2(&pos[3 * i..3 * i + 3], &joints[j]).sqrt(), 0.08);
        }
    }
    let mut out = vec![0.0f32; rows * 3 * v];
    for p in 0..rows {
        let j = p / 9;
        let coef = [rng.signed(), rng.signed(), rng.signed()];
        let row = &mut out[p * 3 * v..(p + 1) * 3 * v];
        for i in 0..v {
            let g = falloff[j * v + i];
            for c in 0..3 {
                let noise = 2e-5 * rng.signed();
                let mut x = (0.004 * g * coef[c] + noise) as f32;
                if x.abs() < 1e-7 {
                    x = if noise < 0.0 { -1e-7 } else { 1e-7 };
                }
                row[3 * i + c] = x;
            }
        }
    }
    out
}

fn build() -> BodyModel {
    let mut rng = SplitMix64::new(DEMO_SEED);
    let (pos, triangles) = template_and_triangles();
    let joint_regressor = joint_regressor(&pos);
    let joints = regress(&joint_regressor, &pos);
    let skinning = skinning_weights(&pos, &bones(&joints));
    let shape = shape_dirs(&pos, &joints, &mut rng);
    let pose = pose_dirs(&pos, &joints, &mut rng);
    BodyModel {
        template: pos.iter().map(|&x| x as f32).collect(),
        shape_dirs: Weights::F32(shape),
        pose_dirs: Weights::F32(pose),
        joint_regressor,
        skinning,
        triangles,
        parents: SMPL_PARENTS.to_vec(),
        joint_names: SMPL_JOINT_NAMES.iter().map(|s| s.to_string()).collect(),
        family: Family::Smpl,
        num_betas: DEMO_BETAS,
        num_expression: 0,
        source: Some(format!("libdsnet demo body (procedural, seed {DEMO_SEED:#x})")),
    }
}

/// The cache of the demo body.
static DEMO: Shared<BodyModel> = Shared::new();

/// A lease of the demo body: built on first use, released with the last lease.
pub(crate) fn demo_body_lease() -> Lease<BodyModel> {
    DEMO.lease(|| Ok::<_, std::convert::Infallible>(build())).unwrap_or_else(|e| match e {})
}

/// The demo body (a copy of the cached one while a demo model keeps it alive, else built anew).
pub fn demo_body() -> BodyModel {
    BodyModel::clone(&demo_body_lease())
}

/// Builds the demo body from scratch (what [`demo_body`] does the first time); for timing.
pub fn build_demo_body() -> BodyModel {
    build()
}
