//! The per-character streaming state: shape cache, dynamics state (frame history and recurrent
//! state), per-frame buffers, outputs of the last step.
//!
//! A [`Character`] owns every buffer a frame needs (allocated once in [`Character::new`]), so
//! [`Character::step`] does not allocate. Every call validates all of its inputs before it changes
//! anything: a failed call leaves the character exactly as it was.
//!
//! The whole streaming state can be saved as a versioned byte blob ([`Character::save_state`],
//! layout in docs/FORMAT.md section 3) and restored into any character of the same model
//! ([`Character::restore_state`]), on any kernel level.

use crate::body::fingerprint::{fnv1a, FNV_OFFSET};
use crate::body::rotation::{self, Mat3};
use crate::body::{normals, skinning};
use crate::decoder::DecoderScratch;
use crate::dynamics::DynamicsState;
use crate::error::{check_finite, check_input, Error, Result};
use crate::model::Model;
use std::sync::Arc;

/// One posed body, stepped frame by frame. `Send`; use from one thread at a time.
#[derive(Debug, Clone)]
pub struct Character {
    model: Arc<Model>,
    /// Shape coefficients, B + E, zero padded.
    betas: Vec<f32>,
    /// Shaped template `T + shape_dirs . betas`, `[V, 3]` (cached per betas).
    v_shaped: Vec<f32>,
    /// Rest joints `J_regressor v_shaped`, `[J, 3]` (cached per betas).
    rest_joints: Vec<f32>,
    rotations: Vec<Mat3>,
    pose_feature: Vec<f32>,
    /// The dynamics model's per-character state (history, recurrent state, buffers).
    dynamics: Option<DynamicsState>,
    /// Dynamic offsets of the last step, `[V, 3]` (zero without dynamics or in a start-up frame).
    dynamic_offsets: Vec<f32>,
    /// The latent of the last dynamics step (empty without dynamics).
    latent: Vec<f32>,
    /// Scratch for [`Character::restore_state`]: max(betas, history, recurrent state) values.
    restore_scratch: Vec<f32>,
    /// Rest-pose offsets of the last step: pose correctives plus dynamic offsets, `[V, 3]`.
    rest_offsets: Vec<f32>,
    /// `v_shaped + rest_offsets`, `[V, 3]`.
    v_posed: Vec<f32>,
    globals: Vec<skinning::Affine>,
    skin_affine: Vec<skinning::Affine>,
    /// Skinning transforms as f32 3x4 without the translation, for LBS, `[J * 12]`.
    skin_f32: Vec<f32>,
    /// Skinning transforms, row-major 4x4 with the translation, `[J * 16]`.
    skinning_transforms: Vec<f32>,
    joints: Vec<f32>,
    vertices: Vec<f32>,
    normals: Vec<f32>,
    normals_valid: bool,
    pose: Vec<f32>,
    transl: [f32; 3],
    frames: u64,
}

impl Character {
    /// A character of `model` with shape coefficients `betas` (up to `model.num_betas()`, missing
    /// ones zero), posed in the rest pose (zero pose, zero translation) until the first step.
    pub fn new(model: Arc<Model>, betas: &[f32]) -> Result<Character> {
        let b = model.body();
        let (v, j) = (b.num_vertices(), b.num_joints());
        check_betas(b.num_shape_coeffs(), betas)?;
        let dynamics = model.dynamics().map(|d| d.new_state());
        let scratch = restore_scratch_len(b.num_shape_coeffs(), dynamics.as_ref());
        let mut c = Character {
            betas: vec![0.0; b.num_shape_coeffs()],
            v_shaped: vec![0.0; 3 * v],
            rest_joints: vec![0.0; 3 * j],
            rotations: vec![rotation::IDENTITY; j],
            pose_feature: vec![0.0; b.pose_feature_len()],
            restore_scratch: vec![0.0; scratch],
            dynamics,
            dynamic_offsets: vec![0.0; 3 * v],
            latent: vec![0.0; model.latent_width()],
            rest_offsets: vec![0.0; 3 * v],
            v_posed: vec![0.0; 3 * v],
            globals: vec![[0.0; 12]; j],
            skin_affine: vec![[0.0; 12]; j],
            skin_f32: vec![0.0; 12 * j],
            skinning_transforms: vec![0.0; 16 * j],
            joints: vec![0.0; 3 * j],
            vertices: vec![0.0; 3 * v],
            normals: vec![0.0; 3 * v],
            normals_valid: false,
            pose: vec![0.0; 3 * j],
            transl: [0.0; 3],
            frames: 0,
            model,
        };
        c.apply_betas(betas);
        c.pose_body();
        Ok(c)
    }

    /// The model this character poses.
    pub fn model(&self) -> &Arc<Model> {
        &self.model
    }

    /// The shape coefficients in use (B + E values, zero padded).
    pub fn betas(&self) -> &[f32] {
        &self.betas
    }

    /// Sets new shape coefficients (up to `num_betas`, missing ones zero) and recomputes the
    /// shaped template and rest joints. The outputs keep describing the last step until the
    /// next [`Character::step`].
    pub fn set_betas(&mut self, betas: &[f32]) -> Result<()> {
        check_betas(self.betas.len(), betas)?;
        self.apply_betas(betas);
        Ok(())
    }

    fn apply_betas(&mut self, betas: &[f32]) {
        let model = Arc::clone(&self.model);
        let body = model.body();
        self.betas.fill(0.0);
        self.betas[..betas.len()].copy_from_slice(betas);
        self.v_shaped.copy_from_slice(&body.template);
        let k = model.kernels();
        k.vecmat_acc(
            &body.shape_dirs,
            self.betas.len(),
            self.v_shaped.len(),
            &self.betas,
            &mut self.v_shaped,
        );
        k.csr_matmat(&body.joint_regressor, &self.v_shaped, 3, &mut self.rest_joints);
    }

    /// Streams one frame: `pose` is J axis-angle triples (root first), `transl` the global
    /// translation (3 values). With dynamics, the frame goes into the history and, once the
    /// features are complete, the network (carrying its recurrent state) and the decoder give the
    /// dynamic offsets, added with the pose correctives to the shaped template before skinning
    /// (joints come from the shaped template alone). During a start-up frame that gives no
    /// offsets, the dynamic offsets are zero and the result is the plain SMPL mesh. Returns the
    /// posed vertices `[V, 3]`; the other outputs are available from the accessors. Validates
    /// everything first: on error nothing changes.
    pub fn step(&mut self, pose: &[f32], transl: &[f32]) -> Result<&[f32]> {
        check_input("pose", pose, self.pose.len())?;
        check_input("transl", transl, 3)?;
        if let Some(state) = &mut self.dynamics {
            let model = &self.model;
            let d = model.dynamics().expect("a character with a dynamics state has dynamics");
            // Validates pose, transl, betas and every buffer before touching the state.
            let produced = d.step(
                model.kernels(),
                state,
                pose,
                transl,
                &self.betas,
                &mut self.dynamic_offsets,
            )?;
            if produced {
                self.latent.copy_from_slice(state.latent());
            }
        }
        self.pose.copy_from_slice(pose);
        self.transl.copy_from_slice(transl);
        self.pose_body();
        self.frames = self.frames.saturating_add(1);
        Ok(&self.vertices)
    }

    /// Stage call, no state change: the input features of the history's newest frame into `out`
    /// (width [`Model::feature_width`]). Fails without dynamics, for a raw-input model, or while
    /// the history is not complete under the start-up policy.
    pub fn features(&self, out: &mut [f32]) -> Result<()> {
        let (d, state) = self.dynamics_parts()?;
        d.features(state, &self.betas, out)
    }

    /// Stage call that CHANGES the recurrent state: runs the network alone on the given input `x`
    /// (features before normalization, width [`Model::feature_width`]) and writes the latent
    /// (width [`Model::latent_width`]) to `latent_out`. The frame history, the frame counter,
    /// [`Character::latent`] and the body outputs are not touched.
    pub fn network_step(&mut self, x: &[f32], latent_out: &mut [f32]) -> Result<()> {
        let model = &self.model;
        let (d, state) = dynamics_parts_mut(model, &mut self.dynamics)?;
        d.network_step(model.kernels(), state, x, latent_out)
    }

    /// Stage call, no state change: the decoder alone on a given `latent`, denormalized into
    /// `offsets_out` (`[V, 3]` dynamic offsets). Only scratch buffers are used.
    pub fn decode(&mut self, latent: &[f32], offsets_out: &mut [f32]) -> Result<()> {
        let model = &self.model;
        let (d, state) = dynamics_parts_mut(model, &mut self.dynamics)?;
        d.decode(model.kernels(), state, latent, offsets_out)
    }

    /// Stage call: the body alone with given dynamic offsets (`[V, 3]`, rest pose) for `pose` and
    /// `transl`. Changes the outputs (vertices, joints, rest and dynamic offsets, transforms) and
    /// the last pose and translation, but neither the frame history, the recurrent state nor the
    /// frame counter. Works without dynamics too. Validates everything first.
    pub fn pose_with_offsets(
        &mut self,
        pose: &[f32],
        transl: &[f32],
        offsets: &[f32],
    ) -> Result<&[f32]> {
        check_input("pose", pose, self.pose.len())?;
        check_input("transl", transl, 3)?;
        check_input("dynamic offsets", offsets, self.dynamic_offsets.len())?;
        self.pose.copy_from_slice(pose);
        self.transl.copy_from_slice(transl);
        self.dynamic_offsets.copy_from_slice(offsets);
        self.pose_body();
        Ok(&self.vertices)
    }

    fn dynamics_parts(&self) -> Result<(&crate::dynamics::DynamicsModel, &DynamicsState)> {
        match (self.model.dynamics(), &self.dynamics) {
            (Some(d), Some(s)) => Ok((d, s)),
            _ => Err(no_dynamics()),
        }
    }

    /// The SMPL forward of the stored pose and translation (inputs already validated).
    fn pose_body(&mut self) {
        self.pose_feature_of_pose();
        let model = Arc::clone(&self.model);
        let body = model.body();
        // Rest-pose offsets: the pose correctives (pose blend shapes) ...
        self.rest_offsets.fill(0.0);
        model.kernels().vecmat_acc(
            &body.pose_dirs,
            self.pose_feature.len(),
            self.rest_offsets.len(),
            &self.pose_feature,
            &mut self.rest_offsets,
        );
        self.finish_pose_body();
    }

    /// First part of [`Character::pose_body`]: joint rotations and pose feature of the stored
    /// pose.
    fn pose_feature_of_pose(&mut self) {
        rotation::pose_rotations(&self.pose, &mut self.rotations);
        rotation::pose_feature(&self.rotations, &mut self.pose_feature);
    }

    /// Last part of [`Character::pose_body`], once `rest_offsets` holds the pose correctives:
    /// adds the dynamic offsets, then the transform chain and skinning.
    fn finish_pose_body(&mut self) {
        let model = Arc::clone(&self.model);
        let body = model.body();
        // ... plus the dynamic offsets (zero without dynamics and in start-up frames), and the
        // posed rest shape, in one pass.
        let posed = self.v_posed.iter_mut().zip(&self.v_shaped);
        for ((o, d), (p, s)) in self.rest_offsets.iter_mut().zip(&self.dynamic_offsets).zip(posed) {
            *o += d;
            *p = s + *o;
        }

        skinning::transform_chain(
            &body.parents,
            &self.rotations,
            &self.rest_joints,
            &mut self.globals,
            &mut self.skin_affine,
        );
        let t = self.transl;
        for (j, (g, a)) in self.globals.iter().zip(&self.skin_affine).enumerate() {
            for i in 0..3 {
                self.joints[3 * j + i] = (g[4 * i + 3] + t[i] as f64) as f32;
            }
            let f = &mut self.skin_f32[12 * j..12 * j + 12];
            for (fi, ai) in f.iter_mut().zip(a) {
                *fi = *ai as f32;
            }
            let m = &mut self.skinning_transforms[16 * j..16 * j + 16];
            for i in 0..3 {
                for c in 0..4 {
                    m[4 * i + c] = a[4 * i + c] as f32;
                }
                m[4 * i + 3] = (a[4 * i + 3] + t[i] as f64) as f32;
            }
            m[12..16].copy_from_slice(&[0.0, 0.0, 0.0, 1.0]);
        }
        model.kernels().lbs(&body.skinning, &self.skin_f32, &self.v_posed, t, &mut self.vertices);
        self.normals_valid = false;
    }

    /// Batch step, first stage (crate-internal; `pose` and `transl` already validated, the
    /// character already checked to be of the batch's model): with dynamics, pushes the frame
    /// into the history and, when its features are complete, writes the normalized network input
    /// to `network_input` and returns true; then stores the pose and translation and writes the
    /// pose feature to `pose_feature_out`. On error nothing has changed.
    pub(crate) fn batch_begin(
        &mut self,
        pose: &[f32],
        transl: &[f32],
        network_input: &mut [f32],
        pose_feature_out: &mut [f32],
    ) -> Result<bool> {
        let mut active = false;
        if let Some(state) = &mut self.dynamics {
            let d = self.model.dynamics().expect("a character with a dynamics state has dynamics");
            active = d.batch_push_features(state, pose, transl, &self.betas, network_input)?;
        }
        self.pose.copy_from_slice(pose);
        self.transl.copy_from_slice(transl);
        self.pose_feature_of_pose();
        pose_feature_out.copy_from_slice(&self.pose_feature);
        Ok(active)
    }

    /// Batch step: the recurrent state of all network layers (flat, layer order), if the
    /// model has dynamics.
    pub(crate) fn batch_recurrent_mut(&mut self) -> Option<&mut [f32]> {
        self.dynamics.as_mut().map(|s| s.network_mut().values_mut())
    }

    /// Batch step, last stage: `latent` is this frame's network output when the network ran
    /// (`None` in a start-up frame or without dynamics); decodes it into the dynamic offsets,
    /// lets `pose_correctives` write the pose blend shapes into the rest offsets, then adds the
    /// dynamic offsets and skins. Counts the frame.
    /// `decoder_scratch`: buffers for the decoder (the batch's, per thread) instead of the
    /// character's own.
    pub(crate) fn batch_finish(
        &mut self,
        latent: Option<&[f32]>,
        decoder_scratch: Option<&mut DecoderScratch>,
        pose_correctives: impl FnOnce(&mut [f32]),
    ) -> Result<()> {
        let model = Arc::clone(&self.model);
        match (latent, &mut self.dynamics, model.dynamics()) {
            (Some(z), Some(state), Some(d)) => {
                let k = model.kernels();
                d.batch_decode(k, state, decoder_scratch, z, &mut self.dynamic_offsets)?;
                self.latent.copy_from_slice(state.latent());
            }
            (None, Some(_), _) => self.dynamic_offsets.fill(0.0),
            _ => {}
        }
        pose_correctives(&mut self.rest_offsets);
        self.finish_pose_body();
        self.frames = self.frames.saturating_add(1);
        Ok(())
    }

    /// Posed vertices of the last step, `[V, 3]` (translation included).
    pub fn vertices(&self) -> &[f32] {
        &self.vertices
    }
    /// Posed joints of the last step, `[J, 3]` (translation included).
    pub fn joints(&self) -> &[f32] {
        &self.joints
    }
    /// Rest-pose offsets of the last step, `[V, 3]`: the pose correctives (pose blend shapes)
    /// plus the dynamic offsets, i.e. posed rest shape minus shaped template.
    pub fn rest_offsets(&self) -> &[f32] {
        &self.rest_offsets
    }
    /// The dynamic offsets of the last step alone, `[V, 3]` in the rest pose: zero without
    /// dynamics and during start-up frames.
    pub fn dynamic_offsets(&self) -> &[f32] {
        &self.dynamic_offsets
    }
    /// The latent of the last step that ran the network (zero before; empty without dynamics).
    pub fn latent(&self) -> &[f32] {
        &self.latent
    }
    /// True when this character's model has dynamics.
    pub fn has_dynamics(&self) -> bool {
        self.dynamics.is_some()
    }
    /// The dynamics state (frame history, recurrent state), if the model has dynamics.
    pub fn dynamics_state(&self) -> Option<&DynamicsState> {
        self.dynamics.as_ref()
    }
    /// The shaped template `[V, 3]` of the current betas (rest pose, no offsets).
    pub fn shaped_template(&self) -> &[f32] {
        &self.v_shaped
    }
    /// The rest-pose joints `[J, 3]` of the current betas.
    pub fn rest_joints(&self) -> &[f32] {
        &self.rest_joints
    }
    /// Per-joint skinning transforms of the last step, `[J * 16]`: row-major 4x4 matrices mapping
    /// rest-pose points (shaped template plus rest offsets) to posed points, translation included.
    pub fn skinning_transforms(&self) -> &[f32] {
        &self.skinning_transforms
    }
    /// Area-weighted unit vertex normals of the last step's vertices, `[V, 3]`, computed on first
    /// request after a step into a preallocated buffer.
    pub fn normals(&mut self) -> &[f32] {
        if !self.normals_valid {
            normals::vertex_normals(
                &self.vertices,
                &self.model.body().triangles,
                &mut self.normals,
            );
            self.normals_valid = true;
        }
        &self.normals
    }
    /// Writes the normals of the last step into `out` (`[V, 3]`) without touching the character.
    pub fn write_normals(&self, out: &mut [f32]) -> Result<()> {
        if out.len() < self.vertices.len() {
            return Err(Error::BufferTooSmall {
                what: "normals".into(),
                needed: self.vertices.len(),
                got: out.len(),
            });
        }
        let out = &mut out[..self.vertices.len()];
        if self.normals_valid {
            out.copy_from_slice(&self.normals);
        } else {
            normals::vertex_normals(&self.vertices, &self.model.body().triangles, out);
        }
        Ok(())
    }
    /// The pose of the last step (J axis-angle triples).
    pub fn pose(&self) -> &[f32] {
        &self.pose
    }
    /// The translation of the last step.
    pub fn transl(&self) -> [f32; 3] {
        self.transl
    }
    /// Number of steps since creation or the last [`Character::reset`] (the index the next step
    /// gets).
    pub fn frame_index(&self) -> u64 {
        self.frames
    }
    /// Forgets the streaming history: the frame counter, the dynamics' frame history, its
    /// recurrent state and the latent; the next step is frame 0 again (start-up included). Betas
    /// and the outputs of the last step (vertices, offsets, ...) are kept.
    pub fn reset(&mut self) {
        self.frames = 0;
        if let Some(state) = &mut self.dynamics {
            state.reset();
        }
        self.latent.fill(0.0);
    }
}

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
struct BlobLengths {
    betas: usize,
    pose: usize,
    offsets: usize,
    latent: usize,
    history: usize,
    recurrent: usize,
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
    fn blob_size(&self) -> Option<usize> {
        self.values()?.checked_mul(4)?.checked_add(STATE_HEADER_LEN + STATE_CHECKSUM_LEN)
    }
}

fn read_u32(b: &[u8], at: usize) -> u32 {
    u32::from_le_bytes(b[at..at + 4].try_into().expect("4 bytes"))
}
fn read_u64(b: &[u8], at: usize) -> u64 {
    u64::from_le_bytes(b[at..at + 8].try_into().expect("8 bytes"))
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

impl Character {
    fn blob_lengths(&self) -> BlobLengths {
        let (history, recurrent) = match &self.dynamics {
            Some(s) => (s.history().map_or(0, |h| h.values().len()), s.network().values().len()),
            None => (0, 0),
        };
        BlobLengths {
            betas: self.betas.len(),
            pose: self.pose.len(),
            offsets: self.dynamic_offsets.len(),
            latent: self.latent.len(),
            history,
            recurrent,
        }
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
        let size = self.state_size();
        if out.len() < size {
            return Err(Error::BufferTooSmall {
                what: "state blob (bytes)".into(),
                needed: size,
                got: out.len(),
            });
        }
        let n = self.blob_lengths();
        let (history_frames, history, recurrent): (u64, &[f32], &[f32]) = match &self.dynamics {
            Some(s) => (
                s.history().map_or(0, |h| h.frames_pushed()),
                s.history().map_or(&[], |h| h.values()),
                s.network().values(),
            ),
            None => (0, &[], &[]),
        };
        let mut w = BlobWriter { out: &mut out[..size], at: 0 };
        w.bytes(&STATE_MAGIC);
        w.bytes(&STATE_VERSION.to_le_bytes());
        w.u64(self.model.identity());
        w.u64(self.frames);
        w.u64(history_frames);
        for len in [n.betas, n.pose, n.offsets, n.latent, n.history, n.recurrent] {
            w.u32(len);
        }
        debug_assert_eq!(w.at, STATE_HEADER_LEN);
        w.f32s(&self.betas);
        w.f32s(&self.pose);
        w.f32s(&self.transl);
        w.f32s(&self.latent);
        w.f32s(history);
        w.f32s(recurrent);
        w.f32s(&self.dynamic_offsets);
        let checksum = fnv1a(FNV_OFFSET, &w.out[..w.at]);
        w.u64(checksum);
        debug_assert_eq!(w.at, size);
        Ok(size)
    }

    /// Restores a blob written by [`Character::save_state`] of a character of the same model.
    /// Everything is checked before the character changes: the magic, the version (an unknown
    /// one is refused), the size (truncated or trailing bytes), the checksum (a garbled blob),
    /// the model identity (a blob of another model is refused), every length and the
    /// finiteness of every value. Afterwards the outputs equal the saved character's and the
    /// next steps continue its stream bit for bit. Does not allocate.
    pub fn restore_state(&mut self, blob: &[u8]) -> Result<()> {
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
        let identity = read_u64(blob, 8);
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
        if identity != self.model.identity() {
            return Err(Error::Mismatch(format!(
                "the state blob was saved by a character of another model (identity {identity:016x}, this model's is {:016x})",
                self.model.identity()
            )));
        }
        let expected = self.blob_lengths();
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
        let data = &blob[STATE_HEADER_LEN..body_end];
        let value = |i: usize| f32::from_le_bytes(data[4 * i..4 * i + 4].try_into().expect("4"));
        if let Some(i) = (0..data.len() / 4).find(|&i| !value(i).is_finite()) {
            return Err(Error::NonFinite {
                what: "state blob values".into(),
                index: i,
                value: value(i),
            });
        }
        let mut at = 0;
        let mut take = |k: usize| {
            let r = at..at + k;
            at += k;
            r
        };
        let (betas, pose, transl) = (take(n.betas), take(n.pose), take(3));
        let (latent, history, recurrent) = (take(n.latent), take(n.history), take(n.recurrent));
        let offsets = take(n.offsets);
        let decode = |r: std::ops::Range<usize>, out: &mut [f32]| {
            for (o, i) in out.iter_mut().zip(r) {
                *o = value(i);
            }
        };

        // Everything is valid: now change the character (the scratch buffer was sized at
        // construction for betas, history and recurrent state, so this does not allocate).
        let mut scratch = std::mem::take(&mut self.restore_scratch);
        if let Some(state) = &mut self.dynamics {
            if let Some(h) = state.history_mut() {
                decode(history, &mut scratch[..n.history]);
                h.restore(history_frames, &scratch[..n.history])?;
            }
            decode(recurrent, &mut scratch[..n.recurrent]);
            state.network_mut().restore(&scratch[..n.recurrent])?;
        }
        decode(betas, &mut scratch[..n.betas]);
        self.apply_betas(&scratch[..n.betas]);
        self.restore_scratch = scratch;
        decode(pose, &mut self.pose);
        decode(transl, &mut self.transl);
        decode(latent, &mut self.latent);
        decode(offsets, &mut self.dynamic_offsets);
        self.frames = frames;
        self.pose_body();
        Ok(())
    }
}

/// Values [`Character::restore_state`] decodes before handing them over: the largest of the
/// betas, the frame history and the recurrent state.
fn restore_scratch_len(num_betas: usize, dynamics: Option<&DynamicsState>) -> usize {
    let (history, recurrent) = match dynamics {
        Some(s) => (s.history().map_or(0, |h| h.values().len()), s.network().values().len()),
        None => (0, 0),
    };
    num_betas.max(history).max(recurrent)
}

fn no_dynamics() -> Error {
    Error::InvalidArgument("the character's model has no dynamics".into())
}

fn dynamics_parts_mut<'a>(
    model: &'a Model,
    state: &'a mut Option<DynamicsState>,
) -> Result<(&'a crate::dynamics::DynamicsModel, &'a mut DynamicsState)> {
    match (model.dynamics(), state.as_mut()) {
        (Some(d), Some(s)) => Ok((d, s)),
        _ => Err(no_dynamics()),
    }
}

fn check_betas(max: usize, betas: &[f32]) -> Result<()> {
    if betas.len() > max {
        return Err(Error::Length {
            what: "betas (at most)".into(),
            expected: max,
            got: betas.len(),
        });
    }
    check_finite("betas", betas)
}
