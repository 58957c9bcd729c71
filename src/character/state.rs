//! Saving and restoring a character's whole streaming state as a state blob (FORMAT.md section
//! 3; the byte layout is [`crate::format::state_blob`]'s).

use super::{
    check_range, Character, MAX_BETA, MAX_DECODE_INTERVAL, MAX_GAIN, MAX_POSE_ANGLE,
    MAX_TRANSLATION,
};
use crate::dynamics::{DynamicsModel, DynamicsState};
use crate::error::{Error, Result};
use crate::format::state_blob::{self, BlobLengths, PlaybackRecord, Section, StateParts};

impl Character {
    /// The state blob's parts, borrowed from this character.
    fn state_parts(&self) -> StateParts<'_> {
        let (history_frames, history, recurrent): (u64, &[f32], &[f32]) = match &self.dynamics {
            Some(s) => (
                s.history().map_or(0, |h| h.frames_pushed()),
                s.history().map_or(&[], |h| h.values()),
                s.network().values(),
            ),
            None => (0, &[], &[]),
        };
        StateParts {
            identity: self.model.identity(),
            frames: self.frames,
            history_frames,
            betas: self.shape.betas(),
            pose: &self.pose,
            transl: &self.transl,
            latent: &self.latent,
            history,
            recurrent,
            offsets: &self.playback.frame,
            prev_offsets: &self.playback.prev_frame,
            decoded: &self.playback.decoded,
            prev_decoded: &self.playback.prev_decoded,
            playback: self.playback.record,
        }
    }

    fn blob_lengths(&self) -> BlobLengths {
        self.state_parts().lengths()
    }

    /// Size in bytes of this character's state blob ([`Character::save_state_into`]); the same
    /// for every character of a model. Does not allocate.
    pub fn state_size(&self) -> usize {
        self.blob_lengths().blob_size().expect("buffers that exist have a size")
    }

    /// The whole streaming state as a versioned byte blob (FORMAT.md section 3): betas, frame
    /// counter, frame history, recurrent state, latent, last pose and translation and the last
    /// dynamic offsets, tagged with the model identity. [`Character::restore_state`] on any
    /// character of the same model (any kernel level) makes it continue exactly as this one.
    pub fn save_state(&self) -> Vec<u8> {
        let mut blob = vec![0u8; self.state_size()];
        self.save_state_into(&mut blob).expect("the blob is sized by state_size");
        blob
    }

    /// Writes the state blob into `out` (at least [`Character::state_size`] bytes) without
    /// allocating; returns the number of bytes written.
    pub fn save_state_into(&self, out: &mut [u8]) -> Result<usize> {
        state_blob::write(&self.state_parts(), out)
    }

    /// Restores a blob written by [`Character::save_state`] of a character of the same model.
    /// Everything is checked before the character changes ([`state_blob::check`]): the magic,
    /// the version (an unknown one is refused), the size (truncated or trailing bytes), the
    /// checksum (a garbled blob), the model identity (a blob of another model is refused), every
    /// length and the finiteness of every value. Afterwards the outputs equal the saved
    /// character's and the next steps continue its stream bit for bit. Does not allocate.
    pub fn restore_state(&mut self, blob: &[u8]) -> Result<()> {
        let checked = state_blob::check(blob, self.model.identity(), self.blob_lengths())?;
        let n = checked.lengths();
        // The blob's inputs must lie in the ranges a step accepts (else its outputs could
        // overflow), checked on the scratch buffer before anything changes.
        let mut scratch = std::mem::take(&mut self.restore_scratch);
        let in_range = [
            (Section::Betas, n.betas, "state blob betas", MAX_BETA, "standard deviations"),
            (Section::Pose, n.pose, "state blob pose", MAX_POSE_ANGLE, "radians"),
            (Section::Transl, 3, "state blob transl", MAX_TRANSLATION, "metres"),
        ]
        .into_iter()
        .try_for_each(|(section, len, what, max, unit)| {
            checked.decode(section, &mut scratch[..len]);
            check_range(what, &scratch[..len], max, unit)
        });
        self.restore_scratch = scratch;
        in_range?;
        self.check_playback_record(&checked.playback)?;
        // Everything is valid: now change the character (the scratch buffer was sized at
        // construction for betas, history and recurrent state, so this does not allocate).
        let mut scratch = std::mem::take(&mut self.restore_scratch);
        if let Some(state) = &mut self.dynamics {
            if let Some(h) = state.history_mut() {
                checked.decode(Section::History, &mut scratch[..n.history]);
                h.restore(checked.history_frames, &scratch[..n.history])?;
            }
            checked.decode(Section::Recurrent, &mut scratch[..n.recurrent]);
            state.network_mut().restore(&scratch[..n.recurrent])?;
        }
        checked.decode(Section::Betas, &mut scratch[..n.betas]);
        self.shape.set_betas(self.model.kernels(), self.model.body(), &scratch[..n.betas]);
        self.restore_scratch = scratch;
        checked.decode(Section::Pose, &mut self.pose);
        checked.decode(Section::Transl, &mut self.transl);
        checked.decode(Section::Latent, &mut self.latent);
        let p = &mut self.playback;
        checked.decode(Section::Offsets, &mut p.frame);
        checked.decode(Section::PrevOffsets, &mut p.prev_frame);
        checked.decode(Section::Decoded, &mut p.decoded);
        checked.decode(Section::PrevDecoded, &mut p.prev_decoded);
        p.record = checked.playback;
        self.frames = checked.frames;
        let rate = self.model.dynamics().map_or(1.0, DynamicsModel::frame_rate);
        self.playback.show((self.playback.record.accumulator * rate) as f32);
        self.pose_body();
        Ok(())
    }
}

/// Values [`Character::restore_state`] decodes before handing them over: the largest of the
/// betas, the pose (both range-checked first), the frame history and the recurrent state.
pub(super) fn restore_scratch_len(
    num_betas: usize,
    pose: usize,
    dynamics: Option<&DynamicsState>,
) -> usize {
    let (history, recurrent) = match dynamics {
        Some(s) => (s.history().map_or(0, |h| h.values().len()), s.network().values().len()),
        None => (0, 0),
    };
    num_betas.max(pose).max(history).max(recurrent)
}

impl Character {
    /// Checks a blob's playback record against this model: the accumulator under one model
    /// frame, the interval and the gains in their ranges.
    fn check_playback_record(&self, r: &PlaybackRecord) -> Result<()> {
        let bad = |m: String| Error::Malformed(format!("state blob playback record: {m}"));
        let rate = self.model.dynamics().map_or(0.0, DynamicsModel::frame_rate);
        // Up to one period (the snap tolerance of `advance` may leave a remainder a hair below).
        if r.accumulator * rate > 1.0 {
            return Err(bad(format!(
                "accumulator {} s is a model frame or more (frame rate {rate} fps)",
                r.accumulator
            )));
        }
        if r.decode_interval > MAX_DECODE_INTERVAL {
            return Err(bad(format!(
                "decode interval {} is above {MAX_DECODE_INTERVAL}",
                r.decode_interval
            )));
        }
        for (what, v) in
            [("gain", r.gain), ("gain target", r.gain_target), ("gain step", r.gain_step)]
        {
            if v > MAX_GAIN {
                return Err(bad(format!("{what} {v} is above {MAX_GAIN}")));
            }
        }
        Ok(())
    }
}
