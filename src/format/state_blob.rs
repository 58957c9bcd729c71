//! The state blob (docs/FORMAT.md section 3): a character's whole streaming state as versioned
//! little-endian bytes, checksummed and tagged with the model identity.
//!
//! This module knows the byte layout only; [`crate::character::Character::save_state`] and
//! [`crate::character::Character::restore_state`] hand it their buffers as plain slices
//! ([`StateParts`]) and decode a [`CheckedBlob`] back into them.

use crate::body::fingerprint::{fnv1a, FNV_OFFSET};
use crate::error::{Error, Result};

/// The first four bytes of a state blob.
pub const STATE_MAGIC: [u8; 4] = *b"DSNS";
/// The state blob format version this library writes and reads.
pub const STATE_VERSION: u32 = 1;
/// Bytes before the f32 data of a state blob (FORMAT.md section 3).
pub const STATE_HEADER_LEN: usize = 56;
/// Bytes of the trailing checksum of a state blob.
pub const STATE_CHECKSUM_LEN: usize = 8;

/// The lengths a state blob's header records, in f32 values.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct BlobLengths {
    /// Shape coefficients.
    pub betas: usize,
    /// Pose values (3 J).
    pub pose: usize,
    /// Dynamic offsets (3 V).
    pub offsets: usize,
    /// Latent values.
    pub latent: usize,
    /// Frame-history values.
    pub history: usize,
    /// Recurrent-state values.
    pub recurrent: usize,
}

impl BlobLengths {
    /// Number of f32 values after the header (betas, pose, transl, latent, history, recurrent
    /// state, dynamic offsets), or `None` on overflow.
    fn values(&self) -> Option<usize> {
        [self.pose, 3, self.latent, self.history, self.recurrent, self.offsets]
            .iter()
            .try_fold(self.betas, |a, &b| a.checked_add(b))
    }
    /// Total blob size in bytes, or `None` on overflow.
    pub fn blob_size(&self) -> Option<usize> {
        self.values()?.checked_mul(4)?.checked_add(STATE_HEADER_LEN + STATE_CHECKSUM_LEN)
    }
}

/// What a blob holds, borrowed from the character that writes it.
#[derive(Clone, Copy, Debug)]
pub struct StateParts<'a> {
    /// The model identity ([`crate::model::Model::identity`]).
    pub identity: u64,
    /// The character's frame counter.
    pub frames: u64,
    /// Frames pushed into the frame history.
    pub history_frames: u64,
    /// Shape coefficients.
    pub betas: &'a [f32],
    /// Last pose.
    pub pose: &'a [f32],
    /// Last translation.
    pub transl: &'a [f32; 3],
    /// Last latent.
    pub latent: &'a [f32],
    /// Frame-history values.
    pub history: &'a [f32],
    /// Recurrent-state values.
    pub recurrent: &'a [f32],
    /// Last dynamic offsets.
    pub offsets: &'a [f32],
}

impl StateParts<'_> {
    /// The lengths of the parts.
    pub fn lengths(&self) -> BlobLengths {
        BlobLengths {
            betas: self.betas.len(),
            pose: self.pose.len(),
            offsets: self.offsets.len(),
            latent: self.latent.len(),
            history: self.history.len(),
            recurrent: self.recurrent.len(),
        }
    }
}

/// Writes little-endian values into a byte slice sized beforehand.
struct BlobWriter<'a> {
    out: &'a mut [u8],
    at: usize,
}

impl BlobWriter<'_> {
    fn bytes(&mut self, b: &[u8]) {
        self.out[self.at..self.at + b.len()].copy_from_slice(b);
        self.at += b.len();
    }
    fn u32(&mut self, v: usize) {
        self.bytes(&(v as u32).to_le_bytes());
    }
    fn u64(&mut self, v: u64) {
        self.bytes(&v.to_le_bytes());
    }
    fn f32s(&mut self, v: &[f32]) {
        for x in v {
            self.bytes(&x.to_le_bytes());
        }
    }
}

/// Writes the blob of `parts` into `out` (at least `parts.lengths().blob_size()` bytes) without
/// allocating; returns the number of bytes written.
///
/// # Errors
/// [`Error::BufferTooSmall`] when `out` is too small.
pub fn write(parts: &StateParts<'_>, out: &mut [u8]) -> Result<usize> {
    let n = parts.lengths();
    let size = n.blob_size().expect("buffers that exist have a size");
    if out.len() < size {
        return Err(Error::BufferTooSmall {
            what: "state blob (bytes)".into(),
            needed: size,
            got: out.len(),
        });
    }
    let mut w = BlobWriter { out: &mut out[..size], at: 0 };
    w.bytes(&STATE_MAGIC);
    w.bytes(&STATE_VERSION.to_le_bytes());
    w.u64(parts.identity);
    w.u64(parts.frames);
    w.u64(parts.history_frames);
    for len in [n.betas, n.pose, n.offsets, n.latent, n.history, n.recurrent] {
        w.u32(len);
    }
    debug_assert_eq!(w.at, STATE_HEADER_LEN);
    w.f32s(parts.betas);
    w.f32s(parts.pose);
    w.f32s(parts.transl);
    w.f32s(parts.latent);
    w.f32s(parts.history);
    w.f32s(parts.recurrent);
    w.f32s(parts.offsets);
    let checksum = fnv1a(FNV_OFFSET, &w.out[..w.at]);
    w.u64(checksum);
    debug_assert_eq!(w.at, size);
    Ok(size)
}

fn read_u32(b: &[u8], at: usize) -> u32 {
    u32::from_le_bytes(b[at..at + 4].try_into().expect("4 bytes"))
}
fn read_u64(b: &[u8], at: usize) -> u64 {
    u64::from_le_bytes(b[at..at + 8].try_into().expect("8 bytes"))
}

/// A blob whose every byte was checked: structure, checksum, model identity, lengths, finite
/// values. Its sections decode into the caller's buffers without allocating.
#[derive(Clone, Copy, Debug)]
pub struct CheckedBlob<'a> {
    /// The f32 data between header and checksum.
    data: &'a [u8],
    lengths: BlobLengths,
    /// The frame counter.
    pub frames: u64,
    /// Frames pushed into the frame history.
    pub history_frames: u64,
}

/// One section of a blob's data, in layout order.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Section {
    /// Shape coefficients.
    Betas,
    /// Last pose.
    Pose,
    /// Last translation (3 values).
    Transl,
    /// Last latent.
    Latent,
    /// Frame-history values.
    History,
    /// Recurrent-state values.
    Recurrent,
    /// Last dynamic offsets.
    Offsets,
}

/// Checks `blob` against the model `identity` and the `expected` lengths of the restoring
/// character. Everything is checked: the magic, the version (an unknown one is refused), the
/// size (truncated or trailing bytes), the checksum (a garbled blob), the model identity (a blob
/// of another model is refused), every length and the finiteness of every value.
pub fn check(blob: &[u8], identity: u64, expected: BlobLengths) -> Result<CheckedBlob<'_>> {
    let bad = |m: String| Error::Malformed(format!("state blob: {m}"));
    if blob.len() < STATE_HEADER_LEN + STATE_CHECKSUM_LEN {
        return Err(bad(format!(
            "truncated: {} bytes, a blob has at least {}",
            blob.len(),
            STATE_HEADER_LEN + STATE_CHECKSUM_LEN
        )));
    }
    if blob[..4] != STATE_MAGIC {
        return Err(bad("not a libdsnet state blob (the magic `DSNS` is missing)".into()));
    }
    let version = read_u32(blob, 4);
    if version != STATE_VERSION {
        return Err(Error::Unsupported(format!(
            "state blob version {version} is unknown (this library reads version {STATE_VERSION})"
        )));
    }
    let blob_identity = read_u64(blob, 8);
    let frames = read_u64(blob, 16);
    let history_frames = read_u64(blob, 24);
    let len = |i: usize| read_u32(blob, 32 + 4 * i) as usize;
    let n = BlobLengths {
        betas: len(0),
        pose: len(1),
        offsets: len(2),
        latent: len(3),
        history: len(4),
        recurrent: len(5),
    };
    match n.blob_size() {
        Some(size) if size == blob.len() => {}
        Some(size) if size > blob.len() => {
            return Err(bad(format!(
                "truncated: {} bytes, its header announces {size}",
                blob.len()
            )))
        }
        Some(size) => {
            return Err(bad(format!(
                "{} bytes, its header announces {size} (trailing bytes)",
                blob.len()
            )))
        }
        None => return Err(bad("its header announces impossible lengths".into())),
    }
    let body_end = blob.len() - STATE_CHECKSUM_LEN;
    if fnv1a(FNV_OFFSET, &blob[..body_end]) != read_u64(blob, body_end) {
        return Err(bad("checksum mismatch: the blob is corrupted".into()));
    }
    if blob_identity != identity {
        return Err(Error::Mismatch(format!(
            "the state blob was saved by a character of another model (identity {blob_identity:016x}, this model's is {identity:016x})"
        )));
    }
    if n != expected {
        return Err(Error::Mismatch(format!(
            "the state blob's lengths {n:?} do not fit this character's {expected:?}"
        )));
    }
    if frames < history_frames {
        return Err(bad(format!(
            "frame counter {frames} is smaller than the history's {history_frames} frames"
        )));
    }
    let checked =
        CheckedBlob { data: &blob[STATE_HEADER_LEN..body_end], lengths: n, frames, history_frames };
    if let Some(i) = (0..checked.data.len() / 4).find(|&i| !checked.value(i).is_finite()) {
        return Err(Error::NonFinite {
            what: "state blob values".into(),
            index: i,
            value: checked.value(i),
        });
    }
    Ok(checked)
}

impl CheckedBlob<'_> {
    fn value(&self, i: usize) -> f32 {
        f32::from_le_bytes(self.data[4 * i..4 * i + 4].try_into().expect("4 bytes"))
    }

    /// The lengths the blob records (those the restoring character expects).
    pub fn lengths(&self) -> BlobLengths {
        self.lengths
    }

    /// The value range of `section` in the data.
    fn range(&self, section: Section) -> std::ops::Range<usize> {
        let n = self.lengths;
        let sizes = [n.betas, n.pose, 3, n.latent, n.history, n.recurrent, n.offsets];
        let index = section as usize;
        let start: usize = sizes[..index].iter().sum();
        start..start + sizes[index]
    }

    /// Decodes `section` into `out` (the section's length, which [`check`] matched against the
    /// expected lengths).
    ///
    /// # Panics
    /// If `out` has another length than the section.
    pub fn decode(&self, section: Section, out: &mut [f32]) {
        let r = self.range(section);
        assert_eq!(out.len(), r.len(), "state blob section {section:?}: wrong buffer length");
        for (o, i) in out.iter_mut().zip(r) {
            *o = self.value(i);
        }
    }
}
