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
/// The state blob format version this library writes (it reads this one and version 1).
pub const STATE_VERSION: u32 = 2;
/// Bytes before the f32 data of a state blob (FORMAT.md section 3): the common header and the
/// playback record.
pub const STATE_HEADER_LEN: usize = COMMON_HEADER_LEN + PLAYBACK_RECORD_LEN;
/// Bytes of the header fields versions 1 and 2 share (magic to the lengths).
const COMMON_HEADER_LEN: usize = 56;
/// Bytes of the playback record of version 2 ([`PlaybackRecord`]).
const PLAYBACK_RECORD_LEN: usize = 48;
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
    /// The value counts of the sections of a blob of `version`, in layout order
    /// ([`Section`]): version 2 appends three offset-sized sections to version 1's seven.
    fn sections(&self, version: u32) -> ([usize; 10], usize) {
        let o = self.offsets;
        let all = [self.betas, self.pose, 3, self.latent, self.history, self.recurrent, o, o, o, o];
        (all, if version == 1 { 7 } else { 10 })
    }
    /// Number of f32 values after the header of a blob of `version`, or `None` on overflow.
    fn values(&self, version: u32) -> Option<usize> {
        let (all, n) = self.sections(version);
        all[..n].iter().try_fold(0usize, |a, &b| a.checked_add(b))
    }
    /// Total size in bytes of a blob of `version`, or `None` on overflow.
    fn size_of_version(&self, version: u32) -> Option<usize> {
        let header = if version == 1 { COMMON_HEADER_LEN } else { STATE_HEADER_LEN };
        self.values(version)?.checked_mul(4)?.checked_add(header + STATE_CHECKSUM_LEN)
    }
    /// Total size in bytes of a blob this library writes, or `None` on overflow.
    pub fn blob_size(&self) -> Option<usize> {
        self.size_of_version(STATE_VERSION)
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
    /// The dynamic offsets of the last model frame.
    pub offsets: &'a [f32],
    /// The dynamic offsets of the model frame before it.
    pub prev_offsets: &'a [f32],
    /// The last decoder output (level of detail).
    pub decoded: &'a [f32],
    /// The decoder output before it.
    pub prev_decoded: &'a [f32],
    /// The clock and the controls.
    pub playback: PlaybackRecord,
}

/// The playback record of a version-2 blob (FORMAT.md section 3): the clock of `advance` and the
/// state of the controls. A version-1 blob restores with [`PlaybackRecord::version1`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PlaybackRecord {
    /// Seconds since the last model frame.
    pub accumulator: f64,
    /// Model frames with dynamic offsets since the dynamics (re)started (the start-up ramp's
    /// clock).
    pub dynamic_frames: u64,
    /// A model frame ran since the dynamics (re)started.
    pub clock_started: bool,
    /// The dynamics are switched on (the target of the fade).
    pub enabled: bool,
    /// `decoded` holds a decoder output (level of detail).
    pub decoded_valid: bool,
    /// Model frames per decoder run.
    pub decode_interval: u32,
    /// Model frames since the last decoder run.
    pub frames_since_decode: u32,
    /// The gain asked for.
    pub gain_target: f32,
    /// The gain of the last model frame.
    pub gain: f32,
    /// The gain change per model frame while it moves to the target.
    pub gain_step: f32,
    /// The on/off fade of the last model frame, 0..=1.
    pub fade: f32,
}

impl PlaybackRecord {
    /// The record a version-1 blob (written before `advance` and the controls existed) stands
    /// for: the clock at a model frame (started when `frames > 0`), the ramp complete, gain 1,
    /// every frame decoded, dynamics on.
    pub fn version1(frames: u64) -> PlaybackRecord {
        PlaybackRecord {
            accumulator: 0.0,
            dynamic_frames: u64::MAX,
            clock_started: frames > 0,
            enabled: true,
            decoded_valid: false,
            decode_interval: 1,
            frames_since_decode: 0,
            gain_target: 1.0,
            gain: 1.0,
            gain_step: 0.0,
            fade: 1.0,
        }
    }

    fn flags(&self) -> u32 {
        u32::from(self.clock_started)
            | u32::from(self.enabled) << 1
            | u32::from(self.decoded_valid) << 2
    }

    fn write(&self, w: &mut BlobWriter<'_>) {
        w.bytes(&self.accumulator.to_le_bytes());
        w.u64(self.dynamic_frames);
        for v in [self.flags(), self.decode_interval, self.frames_since_decode] {
            w.bytes(&v.to_le_bytes());
        }
        w.f32s(&[self.gain_target, self.gain, self.gain_step, self.fade]);
        w.bytes(&0u32.to_le_bytes());
    }

    /// Reads the record at `at` of `b`; checks what the codec can (flags, finite numbers, the
    /// interval's phase); the character checks the ranges that depend on the model.
    fn read(b: &[u8], at: usize) -> Result<PlaybackRecord> {
        let bad = |m: String| Error::Malformed(format!("state blob playback record: {m}"));
        let f32_at = |i: usize| f32::from_le_bytes(b[i..i + 4].try_into().expect("4 bytes"));
        let flags = read_u32(b, at + 16);
        if flags > 0b111 {
            return Err(bad(format!("unknown flags {flags:#x}")));
        }
        if read_u32(b, at + 44) != 0 {
            return Err(bad("the reserved field is not zero".into()));
        }
        let r = PlaybackRecord {
            accumulator: f64::from_le_bytes(b[at..at + 8].try_into().expect("8 bytes")),
            dynamic_frames: read_u64(b, at + 8),
            clock_started: flags & 1 != 0,
            enabled: flags & 2 != 0,
            decoded_valid: flags & 4 != 0,
            decode_interval: read_u32(b, at + 20),
            frames_since_decode: read_u32(b, at + 24),
            gain_target: f32_at(at + 28),
            gain: f32_at(at + 32),
            gain_step: f32_at(at + 36),
            fade: f32_at(at + 40),
        };
        if !(r.accumulator.is_finite() && r.accumulator >= 0.0) {
            return Err(bad(format!("accumulator {} s is not a finite time", r.accumulator)));
        }
        if r.decode_interval == 0 || r.frames_since_decode >= r.decode_interval {
            return Err(bad(format!(
                "decode interval {} with {} frames since the last decode",
                r.decode_interval, r.frames_since_decode
            )));
        }
        for (what, v) in
            [("gain", r.gain), ("gain target", r.gain_target), ("gain step", r.gain_step)]
        {
            if !(v.is_finite() && v >= 0.0) {
                return Err(bad(format!("{what} {v} is not a finite value >= 0")));
            }
        }
        if !(0.0..=1.0).contains(&r.fade) {
            return Err(bad(format!("fade {} is outside 0..=1", r.fade)));
        }
        Ok(r)
    }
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
    parts.playback.write(&mut w);
    debug_assert_eq!(w.at, STATE_HEADER_LEN);
    w.f32s(parts.betas);
    w.f32s(parts.pose);
    w.f32s(parts.transl);
    w.f32s(parts.latent);
    w.f32s(parts.history);
    w.f32s(parts.recurrent);
    w.f32s(parts.offsets);
    w.f32s(parts.prev_offsets);
    w.f32s(parts.decoded);
    w.f32s(parts.prev_decoded);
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
    /// The blob's format version (1 or 2).
    pub version: u32,
    /// The playback record ([`PlaybackRecord::version1`] for a version-1 blob).
    pub playback: PlaybackRecord,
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
    /// The dynamic offsets of the last model frame.
    Offsets,
    /// The dynamic offsets of the model frame before it (version 2; a version-1 blob gives
    /// [`Section::Offsets`]).
    PrevOffsets,
    /// The last decoder output (version 2; zero from a version-1 blob).
    Decoded,
    /// The decoder output before it (version 2; zero from a version-1 blob).
    PrevDecoded,
}

/// Checks `blob` against the model `identity` and the `expected` lengths of the restoring
/// character. Everything is checked: the magic, the version (an unknown one is refused), the
/// size (truncated or trailing bytes), the checksum (a garbled blob), the model identity (a blob
/// of another model is refused), every length and the finiteness of every value.
pub fn check(blob: &[u8], identity: u64, expected: BlobLengths) -> Result<CheckedBlob<'_>> {
    let bad = |m: String| Error::Malformed(format!("state blob: {m}"));
    if blob.len() < COMMON_HEADER_LEN + STATE_CHECKSUM_LEN {
        return Err(bad(format!(
            "truncated: {} bytes, a blob has at least {}",
            blob.len(),
            COMMON_HEADER_LEN + STATE_CHECKSUM_LEN
        )));
    }
    if blob[..4] != STATE_MAGIC {
        return Err(bad("not a libdsnet state blob (the magic `DSNS` is missing)".into()));
    }
    let version = read_u32(blob, 4);
    if version != 1 && version != STATE_VERSION {
        return Err(Error::Unsupported(format!(
            "state blob version {version} is unknown (this library reads versions 1 and {STATE_VERSION})"
        )));
    }
    if version == STATE_VERSION && blob.len() < STATE_HEADER_LEN + STATE_CHECKSUM_LEN {
        return Err(bad(format!(
            "truncated: {} bytes, a version-{version} blob has at least {}",
            blob.len(),
            STATE_HEADER_LEN + STATE_CHECKSUM_LEN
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
    match n.size_of_version(version) {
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
    let (data_start, playback) = if version == 1 {
        (COMMON_HEADER_LEN, PlaybackRecord::version1(frames))
    } else {
        (STATE_HEADER_LEN, PlaybackRecord::read(blob, COMMON_HEADER_LEN)?)
    };
    let checked = CheckedBlob {
        data: &blob[data_start..body_end],
        lengths: n,
        frames,
        history_frames,
        version,
        playback,
    };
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
        let (sizes, _) = self.lengths.sections(self.version);
        let index = section as usize;
        let start: usize = sizes[..index].iter().sum();
        start..start + sizes[index]
    }

    /// Decodes `section` into `out` (the section's length, which [`check`] matched against the
    /// expected lengths). The sections a version-1 blob lacks decode as documented on
    /// [`Section`].
    ///
    /// # Panics
    /// If `out` has another length than the section.
    pub fn decode(&self, section: Section, out: &mut [f32]) {
        let section = match (self.version, section) {
            (1, Section::PrevOffsets) => Section::Offsets,
            (1, Section::Decoded | Section::PrevDecoded) => {
                assert_eq!(out.len(), self.lengths.offsets, "state blob section {section:?}");
                out.fill(0.0);
                return;
            }
            _ => section,
        };
        let r = self.range(section);
        assert_eq!(out.len(), r.len(), "state blob section {section:?}: wrong buffer length");
        for (o, i) in out.iter_mut().zip(r) {
            *o = self.value(i);
        }
    }
}
