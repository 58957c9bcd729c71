//! Body fingerprints (docs/FORMAT.md, "Fingerprint"): 64-bit FNV-1a, written as 16 hex digits.

/// FNV-1a offset basis.
pub const FNV_OFFSET: u64 = 0xcbf2_9ce4_8422_2325;
/// FNV-1a prime.
pub const FNV_PRIME: u64 = 0x0100_0000_01b3;

/// 64-bit FNV-1a of `bytes`, continuing from `hash`.
pub fn fnv1a(mut hash: u64, bytes: &[u8]) -> u64 {
    for &b in bytes {
        hash ^= b as u64;
        hash = hash.wrapping_mul(FNV_PRIME);
    }
    hash
}

/// The sorted, deduplicated undirected edges `(min, max)` of a triangle mesh.
pub fn edges(triangles: &[[u32; 3]]) -> Vec<(u32, u32)> {
    let mut e: Vec<(u32, u32)> = triangles
        .iter()
        .flat_map(|t| [(t[0], t[1]), (t[1], t[2]), (t[2], t[0])])
        .map(|(a, b)| (a.min(b), a.max(b)))
        .collect();
    e.sort_unstable();
    e.dedup();
    e
}

/// Topology fingerprint: FNV-1a over the sorted unique edges, each as two little-endian u32.
pub fn topology(triangles: &[[u32; 3]]) -> u64 {
    edges(triangles).iter().fold(FNV_OFFSET, |h, &(a, b)| {
        let h = fnv1a(h, &a.to_le_bytes());
        fnv1a(h, &b.to_le_bytes())
    })
}

/// Rest-shape fingerprint: FNV-1a over the template's f32 little-endian bytes (`[V, 3]`).
pub fn rest_shape(template: &[f32]) -> u64 {
    template.iter().fold(FNV_OFFSET, |h, v| fnv1a(h, &v.to_le_bytes()))
}

/// A fingerprint as 16 lowercase hex digits.
pub fn hex(fingerprint: u64) -> String {
    format!("{fingerprint:016x}")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fnv1a_known_values() {
        // Published FNV-1a 64 test vectors.
        assert_eq!(fnv1a(FNV_OFFSET, b""), 0xcbf29ce484222325);
        assert_eq!(fnv1a(FNV_OFFSET, b"a"), 0xaf63dc4c8601ec8c);
        assert_eq!(fnv1a(FNV_OFFSET, b"foobar"), 0x85944171f73967e8);
    }

    #[test]
    fn edges_are_undirected_and_unique() {
        let tris = [[0, 1, 2], [2, 1, 3]];
        assert_eq!(edges(&tris), vec![(0, 1), (0, 2), (1, 2), (1, 3), (2, 3)]);
        // Orientation and triangle order do not change the fingerprint.
        assert_eq!(topology(&tris), topology(&[[3, 1, 2], [1, 0, 2]]));
        assert_ne!(topology(&tris), topology(&[[0, 1, 2], [2, 0, 3]]));
    }
}
