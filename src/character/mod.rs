//! The per-character streaming state: the shaped body, the dynamics state (frame history and
//! recurrent state), the posed body of the last step.
//!
//! A [`Character`] owns every buffer a frame needs (allocated once in [`Character::new`]), so
//! [`Character::step`] does not allocate. Every call validates all of its inputs before it changes
//! anything: a failed call leaves the character exactly as it was.
//!
//! A frame runs four stages, in this order, for a single step and for a batch step
//! ([`crate::batch::Batch`]) alike; the batch only computes stages 2 and 3 for many characters
//! at once (matrix-matrix instead of matrix-vector products):
//!
//! 1. `Character::begin_frame`: the frame history, the network input features, the pose;
//! 2. the network ([`crate::dynamics::DynamicsModel::network_forward`]);
//! 3. the pose blend shapes ([`crate::body::posing::PosedBody::pose_correctives`]);
//! 4. `Character::finish_frame`: the decoder, the dynamic offsets, transform chain, skinning.
//!
//! [`Character::advance`] (in `playback.rs`) runs these stages at the model's frame rate from any
//! engine time step and applies the artist and level-of-detail controls.
//!
//! The whole streaming state can be saved as a versioned byte blob ([`Character::save_state`],
//! layout in docs/FORMAT.md section 3, codec in [`crate::format::state_blob`]) and restored into
//! any character of the same model ([`Character::restore_state`]), on any kernel level.

mod playback;
mod state;

use crate::body::posing::{PosedBody, ShapedBody};
use crate::decoder::DecoderScratch;
use crate::dynamics::{DecodeOn, DynamicsModel, DynamicsState};
use crate::error::{check_finite, check_input, Error, Result};
use crate::model::Model;
use crate::pool::{Parts, Team};
use playback::Playback;
use std::sync::Arc;

pub(crate) use playback::{check_dt, AdvancePlan};
pub use playback::{MAX_DECODE_INTERVAL, MAX_GAIN};

pub use crate::format::state_blob::{
    STATE_CHECKSUM_LEN, STATE_HEADER_LEN, STATE_MAGIC, STATE_VERSION,
};

/// Largest accepted |value| of a pose component (axis-angle, radians): far beyond any real pose
/// (the rotation itself is computed in f64 and is exact for any finite angle), small enough that
/// the dynamics features (angle differences times the frame rate, squared terms) stay finite.
pub const MAX_POSE_ANGLE: f32 = 1e4;
/// Largest accepted |value| of a translation component, in metres (1000 km: posed vertices keep
/// about 0.1 m of f32 resolution there; larger worlds re-centre their characters).
pub const MAX_TRANSLATION: f32 = 1e6;
/// Largest accepted |value| of a shape coefficient (betas are in units of standard deviations:
/// real bodies lie within about 5).
pub const MAX_BETA: f32 = 1e3;

/// One posed body, stepped frame by frame. `Send`; use from one thread at a time.
#[derive(Debug, Clone)]
pub struct Character {
    model: Arc<Model>,
    /// The shaped template and rest joints of the current betas.
    shape: ShapedBody,
    /// The per-frame SMPL buffers and the outputs of the last step.
    body: PosedBody,
    /// The dynamics model's per-character state (history, recurrent state, buffers).
    dynamics: Option<DynamicsState>,
    /// The clock, the last model frames' dynamic offsets and the controls.
    playback: Playback,
    /// The latent of the last dynamics step (empty without dynamics).
    latent: Vec<f32>,
    /// Scratch for [`Character::restore_state`]: max(betas, pose, history, recurrent state)
    /// values.
    restore_scratch: Vec<f32>,
    /// The pose of a model frame inside an [`Character::advance`] (interpolated), `[3J]`.
    frame_pose: Vec<f32>,
    /// The pose and translation of the last output.
    pose: Vec<f32>,
    transl: [f32; 3],
    /// Model frames since creation or the last reset.
    frames: u64,
}

impl Character {
    /// A character of `model` with shape coefficients `betas` (up to `model.num_betas()`, missing
    /// ones zero), posed in the rest pose (zero pose, zero translation) until the first step.
    pub fn new(model: Arc<Model>, betas: &[f32]) -> Result<Character> {
        let b = model.body();
        check_betas(b.num_shape_coeffs(), betas)?;
        let dynamics = model.dynamics().map(|d| d.new_state());
        let scratch =
            state::restore_scratch_len(b.num_shape_coeffs(), 3 * b.num_joints(), dynamics.as_ref());
        let playback = Playback::new(3 * b.num_vertices(), model.playback());
        let mut c = Character {
            shape: ShapedBody::new(model.kernels(), b, betas),
            body: PosedBody::new(b),
            restore_scratch: vec![0.0; scratch],
            dynamics,
            playback,
            latent: vec![0.0; model.latent_width()],
            frame_pose: vec![0.0; 3 * b.num_joints()],
            pose: vec![0.0; 3 * b.num_joints()],
            transl: [0.0; 3],
            frames: 0,
            model,
        };
        c.pose_body();
        Ok(c)
    }

    /// The model this character poses.
    pub fn model(&self) -> &Arc<Model> {
        &self.model
    }

    /// The shape coefficients in use (B + E values, zero padded).
    pub fn betas(&self) -> &[f32] {
        self.shape.betas()
    }

    /// Sets new shape coefficients (up to `num_betas`, missing ones zero) and recomputes the
    /// shaped template and rest joints. The outputs keep describing the last step until the
    /// next [`Character::step`].
    pub fn set_betas(&mut self, betas: &[f32]) -> Result<()> {
        check_betas(self.shape.betas().len(), betas)?;
        self.shape.set_betas(self.model.kernels(), self.model.body(), betas);
        Ok(())
    }

    /// Streams one model frame now: `pose` is J axis-angle triples (root first), `transl` the
    /// global translation (3 values). With dynamics, the frame goes into the history and, once
    /// the features are complete, the network (carrying its recurrent state) and the decoder give
    /// the dynamic offsets, added with the pose correctives to the shaped template before
    /// skinning (joints come from the shaped template alone). During a start-up frame that gives
    /// no offsets, the dynamic offsets are zero and the result is the plain SMPL mesh. One call
    /// is one model frame (at [`crate::dynamics::DynamicsModel::frame_rate`]); for engine time
    /// steps use [`Character::advance`]. A translation jump of more than
    /// [`crate::model::PlaybackParams::teleport_distance`] restarts the dynamics (a teleport).
    /// Returns the posed vertices `[V, 3]`; the other outputs are available from the accessors.
    /// Validates everything first: on error nothing changes.
    pub fn step(&mut self, pose: &[f32], transl: &[f32]) -> Result<&[f32]> {
        self.check_frame(pose, transl)?;
        let ran = self.begin_frame(pose, transl)?;
        let model = Arc::clone(&self.model);
        if ran {
            let (d, state) = dynamics_parts_mut(&model, &mut self.dynamics)?;
            d.network_forward(model.kernels(), state, &mut self.playback.frame);
        }
        self.decode_and_correct(Some(ran));
        let frame_rate = model.dynamics().map_or(1.0, DynamicsModel::frame_rate);
        self.finish_output(&AdvancePlan { frame_rate, ..Default::default() });
        Ok(self.body.vertices())
    }

    /// Stages 3 and 2 of a call's last frame, which do not depend on each other: the decode of
    /// a model frame (`Some(ran)`, see [`Character::finish_model_frame`]; `None`: the call ran
    /// no model frame) and the output's pose correctives. One after the other; with
    /// [`Model::parallel_step`], at the same time on the model's workers: whichever thread
    /// takes the decode runs it while the others compute column blocks of the pose blend
    /// shapes ([`PBS_COLUMNS`] each), and join them when done. Every column block is the same
    /// chain of products as in the whole product, so the result is the same bits.
    fn decode_and_correct(&mut self, model_frame: Option<bool>) {
        let model = Arc::clone(&self.model);
        let (kernels, body) = (model.kernels(), model.body());
        if !model.parallel_step() {
            if let Some(ran) = model_frame {
                self.finish_model_frame(ran, None);
            }
            self.body.pose_correctives(kernels, body);
            return;
        }
        let Character { dynamics, playback, latent, body: posed, .. } = self;
        let (feature, rest) = posed.correctives_parts_mut();
        let cols = rest.len();
        let parts = Parts::new(rest, PBS_COLUMNS);
        let correctives = |c: usize| {
            // SAFETY: a team runs each side chunk once, so each column block is taken once.
            let y = unsafe { parts.get(c) };
            y.fill(0.0);
            let rows = feature.len();
            kernels.vecmat_acc_columns(&body.pose_dirs, rows, cols, c * PBS_COLUMNS, feature, y);
        };
        let team = Team::new(model.workers(), cols.div_ceil(PBS_COLUMNS), &correctives);
        if let Some(ran) = model_frame {
            decode_model_frame(&model, dynamics, playback, latent, ran, DecodeOn::Team(&team));
            self.frames = self.frames.saturating_add(1);
        }
        // Without a decode (a start-up frame, level of detail, dynamics off, no model frame).
        team.finish();
    }

    /// Checks a frame's pose (3 J values) and translation (3 values): lengths, finiteness and
    /// the ranges [`MAX_POSE_ANGLE`] and [`MAX_TRANSLATION`].
    pub(crate) fn check_frame(&self, pose: &[f32], transl: &[f32]) -> Result<()> {
        check_input("pose", pose, self.pose.len())?;
        check_input("transl", transl, 3)?;
        check_range("pose", pose, MAX_POSE_ANGLE, "radians")?;
        check_range("transl", transl, MAX_TRANSLATION, "metres")
    }

    /// Frame stage 1 of a step (inputs checked by [`Character::check_frame`]): a model frame at
    /// `pose` ([`Character::begin_model_frame`], after a teleport's restart) and the output's
    /// pose ([`Character::begin_output`]). Returns true when the network runs.
    pub(crate) fn begin_frame(&mut self, pose: &[f32], transl: &[f32]) -> Result<bool> {
        if self.is_teleport(transl, 1.0) {
            self.restart_dynamics();
        }
        let ran = self.begin_model_frame(pose, transl)?;
        self.begin_output(pose, transl);
        Ok(ran)
    }

    /// Stage 1 of a model frame: with dynamics, pushes the frame into the history and, when its
    /// features are complete, computes the normalized network input
    /// ([`Character::network_input`]) and returns true. On error nothing has changed.
    pub(crate) fn begin_model_frame(&mut self, pose: &[f32], transl: &[f32]) -> Result<bool> {
        let mut ran = false;
        if let Some(state) = &mut self.dynamics {
            let d = self.model.dynamics().expect("a character with a dynamics state has dynamics");
            // Validates the state, the betas and (in the history) pose and transl before any change.
            ran = d.begin_frame(state, pose, transl, self.shape.betas())?;
            self.playback.begin_model_frame();
        }
        // From here on the clock runs (teleports are detected against this frame).
        self.playback.record.clock_started = true;
        Ok(ran)
    }

    /// Stage 1 of the output: stores the pose and translation shown and the body's pose feature.
    pub(crate) fn begin_output(&mut self, pose: &[f32], transl: &[f32]) {
        self.pose.copy_from_slice(pose);
        self.transl.copy_from_slice(transl);
        self.body.set_pose(pose);
    }

    /// The normalized network input of this frame (after [`Character::begin_frame`] returned
    /// true); empty without dynamics.
    pub(crate) fn network_input(&self) -> &[f32] {
        self.dynamics.as_ref().map_or(&[], DynamicsState::network_input)
    }

    /// The pose feature of this frame (after [`Character::begin_frame`]).
    pub(crate) fn pose_feature(&self) -> &[f32] {
        self.body.pose_feature()
    }

    /// Frame stage 2 of a batch: the recurrent state of all network layers (flat, layer order)
    /// and where the network's output goes, if the model has dynamics.
    pub(crate) fn network_parts_mut(&mut self) -> Option<(&mut [f32], &mut [f32])> {
        let d = self.model.dynamics()?;
        let state = self.dynamics.as_mut()?;
        // Split borrows: the recurrent state and the latent are distinct fields of the state.
        let (recurrent, output) = state.recurrent_and_output_mut(d, &mut self.playback.frame);
        Some((recurrent, output))
    }

    /// Frame stage 3 of a batch: the rest offsets to write the pose correctives into.
    pub(crate) fn rest_offsets_mut(&mut self) -> &mut [f32] {
        self.body.rest_offsets_mut()
    }

    /// Frame stage 4 of a step, once the network ran (`ran`, its output where stage 2 leaves it)
    /// and the rest offsets hold the pose correctives: the model frame's offsets, then skinning.
    /// `decoder_scratch`: buffers for the decoder (a batch's, per thread) instead of the
    /// character's own.
    pub(crate) fn finish_frame(&mut self, ran: bool, decoder_scratch: Option<&mut DecoderScratch>) {
        self.finish_model_frame(ran, decoder_scratch);
        let frame_rate = self.model.dynamics().map_or(1.0, DynamicsModel::frame_rate);
        self.finish_output(&AdvancePlan { frame_rate, ..Default::default() });
    }

    /// Stage 3 of a model frame: decodes the dynamic offsets (zero in a start-up frame) with the
    /// controls applied, and counts the frame.
    pub(crate) fn finish_model_frame(
        &mut self,
        ran: bool,
        decoder_scratch: Option<&mut DecoderScratch>,
    ) {
        let model = Arc::clone(&self.model);
        let (dynamics, playback, latent) =
            (&mut self.dynamics, &mut self.playback, &mut self.latent);
        let on = decoder_scratch.map_or(DecodeOn::Own, DecodeOn::Scratch);
        decode_model_frame(&model, dynamics, playback, latent, ran, on);
        self.frames = self.frames.saturating_add(1);
    }

    /// The end of a bake chunk ([`crate::bake::Bake`]) whose frames went through
    /// [`Character::begin_frame`] and whose offsets the bake computed: counts the `frames`
    /// (`dynamic_frames` of them with offsets), takes the latent of the last frame that ran
    /// (`None`: the dynamics state's; empty: unchanged), the last two frames' offsets (`prev`
    /// `None` for a one-frame chunk: its `begin_frame` kept the one before) and poses the body at
    /// the last frame, as stepping those frames would leave it.
    pub(crate) fn finish_bake(
        &mut self,
        frames: u64,
        dynamic_frames: u64,
        latent: Option<&[f32]>,
        last: &[f32],
        prev: Option<&[f32]>,
    ) {
        match latent {
            Some([]) => {}
            Some(z) => self.latent.copy_from_slice(z),
            None => {
                if let Some(s) = &self.dynamics {
                    self.latent.copy_from_slice(s.latent());
                }
            }
        }
        let p = &mut self.playback;
        if let Some(prev) = prev {
            p.prev_frame.copy_from_slice(prev);
        }
        p.frame.copy_from_slice(last);
        p.interpolated = false;
        p.record.accumulator = 0.0;
        p.record.clock_started = true;
        p.record.dynamic_frames = p.record.dynamic_frames.saturating_add(dynamic_frames);
        self.frames = self.frames.saturating_add(frames);
        self.pose_body();
    }

    /// Stage call, no state change: the input features of the history's newest frame into `out`
    /// (width [`Model::feature_width`]). Fails without dynamics, for a raw-input model, or while
    /// the history is not complete under the start-up policy.
    pub fn features(&self, out: &mut [f32]) -> Result<()> {
        let (d, state) = self.dynamics_parts()?;
        d.features(state, self.shape.betas(), out)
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
    /// `offsets_out` (`[V, 3]` dynamic offsets). Only scratch buffers are used. With
    /// [`Model::parallel_step`], on the model's worker threads too (the same bits).
    pub fn decode(&mut self, latent: &[f32], offsets_out: &mut [f32]) -> Result<()> {
        let model = &self.model;
        let (d, state) = dynamics_parts_mut(model, &mut self.dynamics)?;
        if model.parallel_step() {
            let team = Team::new(model.workers(), 0, &|_| {});
            return d.decode_on(model.kernels(), state, DecodeOn::Team(&team), latent, offsets_out);
        }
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
        self.check_frame(pose, transl)?;
        check_input("dynamic offsets", offsets, self.playback.frame.len())?;
        self.pose.copy_from_slice(pose);
        self.transl.copy_from_slice(transl);
        // Shown as a model frame's offsets at this instant.
        self.playback.frame.copy_from_slice(offsets);
        self.playback.record.accumulator = 0.0;
        self.playback.interpolated = false;
        self.pose_body();
        Ok(self.body.vertices())
    }

    fn dynamics_parts(&self) -> Result<(&DynamicsModel, &DynamicsState)> {
        match (self.model.dynamics(), &self.dynamics) {
            (Some(d), Some(s)) => Ok((d, s)),
            _ => Err(no_dynamics()),
        }
    }

    /// The SMPL forward of the stored pose, translation and dynamic offsets.
    fn pose_body(&mut self) {
        let model = &self.model;
        let (k, b) = (model.kernels(), model.body());
        let offsets = self.playback.shown_offsets();
        self.body.pose(k, b, &self.shape, &self.pose, self.transl, Some(offsets));
    }

    /// The last part of the SMPL forward, once the rest offsets hold the pose correctives.
    fn finish_body(&mut self) {
        let model = &self.model;
        let (k, b) = (model.kernels(), model.body());
        let offsets = self.playback.shown_offsets();
        self.body.finish(k, b, &self.shape, Some(offsets), self.transl);
    }

    /// Posed vertices of the last step, `[V, 3]` (translation included).
    pub fn vertices(&self) -> &[f32] {
        self.body.vertices()
    }
    /// Posed joints of the last step, `[J, 3]` (translation included).
    pub fn joints(&self) -> &[f32] {
        self.body.joints()
    }
    /// Rest-pose offsets of the last step, `[V, 3]`: the pose correctives (pose blend shapes)
    /// plus the dynamic offsets, i.e. posed rest shape minus shaped template.
    pub fn rest_offsets(&self) -> &[f32] {
        self.body.rest_offsets()
    }
    /// The dynamic offsets of the last output alone, `[V, 3]` in the rest pose (after an
    /// [`Character::advance`], interpolated between the last two model frames): zero without
    /// dynamics and during start-up frames.
    pub fn dynamic_offsets(&self) -> &[f32] {
        self.playback.shown_offsets()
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
        self.shape.template()
    }
    /// The rest-pose joints `[J, 3]` of the current betas.
    pub fn rest_joints(&self) -> &[f32] {
        self.shape.rest_joints()
    }
    /// Per-joint skinning transforms of the last step, `[J * 16]`: row-major 4x4 matrices mapping
    /// rest-pose points (shaped template plus rest offsets) to posed points, translation included.
    pub fn skinning_transforms(&self) -> &[f32] {
        self.body.skinning_transforms()
    }
    /// Area-weighted unit vertex normals of the last step's vertices, `[V, 3]`, computed on first
    /// request after a step into a preallocated buffer.
    pub fn normals(&mut self) -> &[f32] {
        self.body.normals(self.model.body())
    }
    /// Writes the normals of the last step into `out` (`[V, 3]`) without touching the character.
    pub fn write_normals(&self, out: &mut [f32]) -> Result<()> {
        let n = self.body.vertices().len();
        if out.len() < n {
            return Err(Error::BufferTooSmall {
                what: "normals".into(),
                needed: n,
                got: out.len(),
            });
        }
        self.body.write_normals(self.model.body(), &mut out[..n]);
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
    /// Number of model frames since creation or the last [`Character::reset`] (the index the
    /// next one gets).
    pub fn frame_index(&self) -> u64 {
        self.frames
    }
    /// Forgets the streaming history: the frame counter, the dynamics' frame history, its
    /// recurrent state, the latent, the clock of [`Character::advance`] and the start-up ramp;
    /// the next step is frame 0 again (start-up included). Betas, controls and the outputs of
    /// the last step (vertices, offsets, ...) are kept.
    pub fn reset(&mut self) {
        self.frames = 0;
        self.restart_dynamics();
    }
}

fn no_dynamics() -> Error {
    Error::InvalidArgument("the character's model has no dynamics".into())
}

/// Columns of the pose blend shapes per block of a parallel frame
/// ([`Character::decode_and_correct`]): whole cache lines of the output, about 850 KB of f32
/// weights (207 rows), about 20 blocks for the SMPL mesh.
const PBS_COLUMNS: usize = 1024;

/// The decode of a model frame on a character's parts ([`Character::finish_model_frame`]
/// without the frame count): the dynamic offsets with the controls applied, and the latent; the
/// decode runs where `on` says.
fn decode_model_frame(
    model: &Model,
    dynamics: &mut Option<DynamicsState>,
    playback: &mut Playback,
    latent: &mut [f32],
    ran: bool,
    on: DecodeOn<'_>,
) {
    if let (Some(state), Some(d)) = (dynamics, model.dynamics()) {
        let (k, params) = (model.kernels(), model.playback());
        playback.finish_model_frame(k, d, state, ran, on, params);
        if ran {
            latent.copy_from_slice(state.latent());
        }
    }
}

fn dynamics_parts_mut<'a>(
    model: &'a Model,
    state: &'a mut Option<DynamicsState>,
) -> Result<(&'a DynamicsModel, &'a mut DynamicsState)> {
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
    check_finite("betas", betas)?;
    check_range("betas", betas, MAX_BETA, "standard deviations")
}

/// Checks `|v| <= max` for every value (finite values, checked before).
fn check_range(what: &str, values: &[f32], max: f32, unit: &str) -> Result<()> {
    match values.iter().position(|v| v.abs() > max) {
        Some(i) => Err(Error::InvalidArgument(format!(
            "{what}: value {i} is {}, outside the accepted range -{max:e}..={max:e} {unit}",
            values[i]
        ))),
        None => Ok(()),
    }
}
