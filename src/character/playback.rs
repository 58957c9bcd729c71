//! The game-loop side of a character: the clock of [`Character::advance`], the dynamic offsets of
//! the last two model frames it interpolates between, and the controls applied per model frame
//! (gain, start-up ramp, vertex weights, decode interval, dynamics on/off).
//!
//! A model frame's dynamic offsets are `O * s * w[v]`: `O` the decoder's output (with a decode
//! interval `k > 1`, the decodes' linear interpolation), `s = gain * ramp * fade` and `w` the
//! vertex weights. At the defaults (`s == 1`, no weights, `k == 1`) the decoder writes the
//! offsets directly: no pass over the vertices is added.

use super::Character;
use crate::body::rotation::{interpolate_pose, interpolate_translation};
use crate::dynamics::{DecodeOn, DynamicsModel, DynamicsState};
use crate::error::{Error, Result};
use crate::format::state_blob::PlaybackRecord;
use crate::kernels::Kernels;
use crate::model::{check_vertex_weights, PlaybackParams};
use std::sync::Arc;

/// The largest gain of [`Character::set_gain`].
pub const MAX_GAIN: f32 = 10.0;
/// The largest decode interval of [`Character::set_decode_interval`].
pub const MAX_DECODE_INTERVAL: u32 = 64;
/// Two model-frame counts closer than this (relative) are equal: `advance` snaps the accumulated
/// time to a model frame there, so `dt = 1 / frame_rate` (inexact in binary) lands on frames.
const SNAP: f64 = 1e-9;

/// The clock, the last two model frames' offsets and the controls of one character.
#[derive(Clone, Debug)]
pub(crate) struct Playback {
    /// The clock and the controls (what a state blob saves).
    pub(super) record: PlaybackRecord,
    /// Dynamic offsets of the last model frame, `[V, 3]`.
    pub(super) frame: Vec<f32>,
    /// Dynamic offsets of the model frame before it.
    pub(super) prev_frame: Vec<f32>,
    /// The offsets shown between model frames (`prev_frame` to `frame` by the accumulated time);
    /// used while `interpolated`.
    pub(super) shown: Vec<f32>,
    pub(super) interpolated: bool,
    /// The last decoder output and the one before (decode interval > 1).
    pub(super) decoded: Vec<f32>,
    pub(super) prev_decoded: Vec<f32>,
    /// The vertex weights in use (the model's unless the character set its own).
    pub(super) weights: Option<Arc<[f32]>>,
}

impl Playback {
    /// The state of a new character: clock stopped, controls at their defaults, the model's
    /// vertex weights.
    pub(super) fn new(num_values: usize, params: &PlaybackParams) -> Playback {
        let n = num_values;
        Playback {
            record: PlaybackRecord { dynamic_frames: 0, ..PlaybackRecord::version1(0) },
            frame: vec![0.0; num_values],
            prev_frame: vec![0.0; n],
            shown: vec![0.0; n],
            interpolated: false,
            decoded: vec![0.0; n],
            prev_decoded: vec![0.0; n],
            weights: params.vertex_weights.clone(),
        }
    }

    /// The dynamic offsets the last output shows.
    pub(super) fn shown_offsets(&self) -> &[f32] {
        if self.interpolated {
            &self.shown
        } else {
            &self.frame
        }
    }

    /// Forgets the dynamics' past (a reset or teleport): the clock stops, the ramp restarts.
    /// The last offsets stay shown until the next model frame; settings (gain target, interval,
    /// on/off, weights) stay; the gain and the fade jump to their targets at the next model
    /// frame.
    pub(super) fn restart(&mut self) {
        let r = &mut self.record;
        r.clock_started = false;
        r.accumulator = 0.0;
        r.dynamic_frames = 0;
        r.decoded_valid = false;
        r.frames_since_decode = 0;
        // Not outputs: cleared so a restarted character's state equals a new one's.
        self.prev_frame.fill(0.0);
        self.decoded.fill(0.0);
        self.prev_decoded.fill(0.0);
    }

    /// Stage 1 of a model frame: the last frame's offsets become the previous ones (none before
    /// the first model frame: they stay zero; the frame's own are written in stage 3).
    pub(super) fn begin_model_frame(&mut self) {
        if self.record.clock_started {
            std::mem::swap(&mut self.frame, &mut self.prev_frame);
        }
    }

    /// Moves the gain and the fade one model frame towards their targets.
    fn update_controls(&mut self, params: &PlaybackParams, frame_rate: f64) {
        let r = &mut self.record;
        let first = r.dynamic_frames == 0;
        if r.gain != r.gain_target {
            let d = r.gain_target - r.gain;
            r.gain = if first || r.gain_step == 0.0 || d.abs() <= r.gain_step {
                r.gain_target
            } else {
                r.gain + r.gain_step.copysign(d)
            };
        }
        let target = if r.enabled { 1.0 } else { 0.0 };
        if r.fade != target {
            let frames = f64::from(params.transition_seconds) * frame_rate;
            let step = if first || frames < 1.0 { 1.0 } else { (1.0 / frames) as f32 };
            let d = target - r.fade;
            r.fade = if d.abs() <= step { target } else { r.fade + step.copysign(d) };
        }
    }

    /// Stage 3 of a model frame (after the network, `ran`: not a start-up frame): the decoder
    /// (unless skipped by the level of detail), then the frame's offsets with the controls.
    pub(super) fn finish_model_frame(
        &mut self,
        kernels: &Kernels,
        d: &DynamicsModel,
        state: &mut DynamicsState,
        ran: bool,
        on: DecodeOn<'_>,
        params: &PlaybackParams,
    ) {
        let frame_rate = d.frame_rate();
        self.update_controls(params, frame_rate);
        if !ran {
            self.frame.fill(0.0);
            return;
        }
        let r = &mut self.record;
        r.dynamic_frames = r.dynamic_frames.saturating_add(1);
        if !r.enabled && r.fade == 0.0 {
            // Off: the network stepped (its state stays right); nothing to decode or show.
            self.frame.fill(0.0);
            r.decoded_valid = false;
            r.frames_since_decode = 0;
            return;
        }
        let ramp = match params.startup_ramp_seconds {
            0.0 => 1.0,
            s => smoothstep(r.dynamic_frames as f64 / (f64::from(s) * frame_rate)) as f32,
        };
        let scale = r.gain * ramp * r.fade;
        let weights = self.weights.as_deref();
        // A model without a decoder has nothing to skip: its interval is 1.
        let k = if d.decoder().is_some() { r.decode_interval } else { 1 };
        if k == 1 {
            d.finish_frame_on(kernels, state, on, &mut self.frame);
            r.decoded_valid = false;
            apply_scale(&mut self.frame, scale, weights);
            return;
        }
        if r.frames_since_decode == 0 || !r.decoded_valid {
            std::mem::swap(&mut self.decoded, &mut self.prev_decoded);
            d.finish_frame_on(kernels, state, on, &mut self.decoded);
            if !r.decoded_valid {
                self.prev_decoded.copy_from_slice(&self.decoded);
            }
            r.decoded_valid = true;
            r.frames_since_decode = 0;
        }
        let t = (r.frames_since_decode + 1) as f32 / k as f32;
        r.frames_since_decode = (r.frames_since_decode + 1) % k;
        let (a, b) = (&self.prev_decoded, &self.decoded);
        for (i, o) in self.frame.iter_mut().enumerate() {
            let w = weights.map_or(1.0, |w| w[i / 3]);
            // At t = 1 exactly the last decode (as a decode every frame would give).
            let v = if t == 1.0 { b[i] } else { a[i] + t * (b[i] - a[i]) };
            *o = v * (scale * w);
        }
    }

    /// The offsets shown `fraction` (0..1) of a model frame after the last one: interpolated
    /// between the last two model frames (none at 0).
    pub(super) fn show(&mut self, fraction: f32) {
        self.interpolated = fraction > 0.0;
        if self.interpolated {
            let (a, b) = (&self.prev_frame, &self.frame);
            for ((o, &x), &y) in self.shown.iter_mut().zip(a).zip(b) {
                *o = x + fraction * (y - x);
            }
        }
    }
}

/// Multiplies the offsets by `scale` and the vertex weights (nothing at 1 without weights).
fn apply_scale(offsets: &mut [f32], scale: f32, weights: Option<&[f32]>) {
    match weights {
        None if scale == 1.0 => {}
        None => offsets.iter_mut().for_each(|o| *o *= scale),
        Some(w) => {
            for (o, &w) in offsets.chunks_exact_mut(3).zip(w) {
                o.iter_mut().for_each(|o| *o *= scale * w);
            }
        }
    }
}

/// `3x^2 - 2x^3` of `x` clamped to 0..=1.
fn smoothstep(x: f64) -> f64 {
    let x = x.clamp(0.0, 1.0);
    x * x * (3.0 - 2.0 * x)
}

/// The model frames one [`Character::advance`] runs: frames `first..=last` of the call (counted
/// from 1 at the first model frame after the previous call), and the time left over.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub(crate) struct AdvancePlan {
    /// The first and last model frame of the call to run (`first > last`: none).
    pub first: u64,
    pub last: u64,
    /// Seconds since the last model frame before the call.
    pub accumulator: f64,
    /// The call's time step, seconds.
    pub dt: f64,
    /// The model's frame rate.
    pub frame_rate: f64,
    /// Seconds since the last model frame after the call.
    pub remainder: f64,
    /// The dynamics restart at the call's pose (first call, reset or teleport).
    pub restart: bool,
}

impl AdvancePlan {
    /// Model frames to run.
    pub fn frames(&self) -> u64 {
        // `last` may be u64::MAX (a huge `dt` saturates the frame count): no `last + 1`.
        if self.first > self.last {
            0
        } else {
            self.last - self.first + 1
        }
    }

    /// Where model frame `k` (`first..=last`) lies between the previous call's pose (0) and this
    /// call's (1).
    pub fn fraction(&self, k: u64) -> f64 {
        if k == self.last && self.remainder == 0.0 {
            return 1.0;
        }
        ((k as f64 / self.frame_rate - self.accumulator) / self.dt).clamp(0.0, 1.0)
    }

    /// The leftover as a fraction of a model frame.
    pub fn remainder_fraction(&self) -> f32 {
        (self.remainder * self.frame_rate) as f32
    }
}

/// Checks an engine time step: finite and positive.
pub(crate) fn check_dt(dt: f64) -> Result<()> {
    if dt.is_finite() && dt > 0.0 {
        Ok(())
    } else {
        Err(Error::InvalidArgument(format!("dt is {dt} seconds: expected a finite time step > 0")))
    }
}

impl Character {
    /// Advances the character by `dt` seconds of engine time to `pose` and `transl` (the pose at
    /// the end of the step), at any frame rate: the model runs at its own rate
    /// ([`crate::dynamics::DynamicsModel::frame_rate`]) as many times as the accumulated time
    /// allows (at most [`PlaybackParams::max_steps_per_advance`]; older excess time is dropped),
    /// each model frame fed the pose of its instant (per-joint slerp and translation lerp from
    /// the previous call's pose, [`interpolate_pose`]). Returns the body at `pose` with the
    /// dynamic offsets interpolated between the last two model frames by the time left over:
    /// the offsets lag the input by less than one model frame (no extrapolation).
    ///
    /// The first call after creation, [`Character::reset`] or a teleport runs one model frame at
    /// `pose` and starts the clock there (`dt` is checked but not used). A translation jump of
    /// more than [`PlaybackParams::teleport_distance`] per model frame is a teleport
    /// ([`Character::teleport`]). With `dt == 1 / frame_rate` on every call the results equal
    /// [`Character::step`]'s bit for bit. Without dynamics, just poses the body. Validates
    /// everything first (`dt` finite and > 0): on error nothing changes. Does not allocate.
    pub fn advance(&mut self, pose: &[f32], transl: &[f32], dt: f64) -> Result<&[f32]> {
        let plan = self.plan_advance(pose, transl, dt)?;
        let model = Arc::clone(&self.model);
        // The last model frame's decode waits for the output's pose, so that it can run beside
        // the pose correctives (`decode_and_correct`); it depends on neither.
        let mut last = None;
        for k in plan.first..=plan.last {
            let ran = self.begin_planned_frame(&plan, k, pose, transl)?;
            if ran {
                let (d, state) = super::dynamics_parts_mut(&model, &mut self.dynamics)?;
                d.network_forward(model.kernels(), state, &mut self.playback.frame);
            }
            if k < plan.last {
                self.finish_model_frame(ran, None);
            } else {
                last = Some(ran);
            }
        }
        self.begin_output(pose, transl);
        self.decode_and_correct(last);
        self.finish_output(&plan);
        Ok(self.body.vertices())
    }

    /// Restarts the dynamics at `pose` and `transl` as if the character had just been created
    /// there (frame history, recurrent state, start-up ramp and clock; not the betas, gain,
    /// interval or weights) and runs its first model frame: no velocity spike from the jump.
    /// Returns the posed vertices. Validates first: on error nothing changes.
    pub fn teleport(&mut self, pose: &[f32], transl: &[f32]) -> Result<&[f32]> {
        self.check_frame(pose, transl)?;
        let plan = self.restart_plan();
        let model = Arc::clone(&self.model);
        let ran = self.begin_planned_frame(&plan, 1, pose, transl)?;
        if ran {
            let (d, state) = super::dynamics_parts_mut(&model, &mut self.dynamics)?;
            d.network_forward(model.kernels(), state, &mut self.playback.frame);
        }
        self.begin_output(pose, transl);
        self.decode_and_correct(Some(ran));
        self.finish_output(&plan);
        Ok(self.body.vertices())
    }

    /// The plan of a call that restarts the dynamics: one model frame at the call's pose.
    fn restart_plan(&self) -> AdvancePlan {
        let frame_rate = self.model.dynamics().map_or(1.0, DynamicsModel::frame_rate);
        let (first, last) = if self.dynamics.is_some() { (1, 1) } else { (1, 0) };
        AdvancePlan {
            first,
            last,
            frame_rate,
            dt: 1.0 / frame_rate,
            restart: true,
            ..Default::default()
        }
    }

    /// True when moving to `transl` over `frames` model frames (at least 1) is a teleport.
    pub(super) fn is_teleport(&self, transl: &[f32], frames: f64) -> bool {
        let limit = self.model.playback().teleport_distance;
        if limit == 0.0 || !self.playback.record.clock_started {
            return false;
        }
        let d2: f64 =
            (0..3).map(|i| (f64::from(transl[i]) - f64::from(self.transl[i])).powi(2)).sum();
        d2.sqrt() / frames.max(1.0) > f64::from(limit)
    }

    /// Validates an advance (frame, `dt`) and plans its model frames. Changes nothing.
    pub(crate) fn plan_advance(
        &self,
        pose: &[f32],
        transl: &[f32],
        dt: f64,
    ) -> Result<AdvancePlan> {
        self.check_frame(pose, transl)?;
        check_dt(dt)?;
        let Some(d) = self.model.dynamics() else {
            return Ok(AdvancePlan {
                first: 1,
                last: 0,
                dt,
                frame_rate: 1.0,
                ..Default::default()
            });
        };
        let frame_rate = d.frame_rate();
        let rec = &self.playback.record;
        if !rec.clock_started || self.is_teleport(transl, dt * frame_rate) {
            return Ok(AdvancePlan { dt, ..self.restart_plan() });
        }
        let q = (rec.accumulator + dt) * frame_rate;
        let nearest = q.round();
        let (frames, remainder) = if (q - nearest).abs() <= SNAP * nearest.max(1.0) {
            (nearest, 0.0)
        } else {
            let n = q.floor();
            (n, ((q - n) / frame_rate).max(0.0))
        };
        let last = frames as u64;
        let max = self.model.playback().max_steps_per_advance as u64;
        let first = last.saturating_sub(max - 1).max(1);
        Ok(AdvancePlan {
            first,
            last,
            accumulator: rec.accumulator,
            dt,
            frame_rate,
            remainder,
            restart: false,
        })
    }

    /// Stage 1 of model frame `k` of `plan` towards `pose` and `transl` (both checked): restarts
    /// the dynamics if the plan says so (at its first frame), interpolates the frame's pose and
    /// pushes it into the dynamics. Returns true when the network runs (not a start-up frame).
    pub(crate) fn begin_planned_frame(
        &mut self,
        plan: &AdvancePlan,
        k: u64,
        pose: &[f32],
        transl: &[f32],
    ) -> Result<bool> {
        if plan.restart && k == plan.first {
            self.restart_dynamics();
        }
        let t = plan.fraction(k);
        let mut frame_pose = std::mem::take(&mut self.frame_pose);
        interpolate_pose(&self.pose, pose, t, &mut frame_pose);
        let mut frame_transl = [0.0f32; 3];
        interpolate_translation(&self.transl, transl, t, &mut frame_transl);
        let ran = self.begin_model_frame(&frame_pose, &frame_transl);
        self.frame_pose = frame_pose;
        ran
    }

    /// The output stage of a plan: the clock after it and the offsets shown (stage 4 of the
    /// frame; the body's pose and correctives are set).
    pub(crate) fn finish_output(&mut self, plan: &AdvancePlan) {
        self.playback.record.accumulator = plan.remainder;
        self.playback.record.clock_started = true;
        self.playback.show(plan.remainder_fraction());
        self.finish_body();
    }

    /// Forgets the dynamics' past: frame history, recurrent state, latent, ramp and clock.
    pub(super) fn restart_dynamics(&mut self) {
        if let Some(state) = &mut self.dynamics {
            state.reset();
        }
        self.latent.fill(0.0);
        self.playback.restart();
    }

    /// Sets the dynamics gain (0 = plain SMPL, 1 = the model, above 1 exaggerates; at most
    /// [`MAX_GAIN`]). A change moves linearly over [`PlaybackParams::transition_seconds`] of
    /// model frames, so it does not pop; before the first dynamic frame (and after a reset or a
    /// teleport) it applies at once. Any time; on error nothing changes.
    pub fn set_gain(&mut self, gain: f32) -> Result<()> {
        if !(0.0..=MAX_GAIN).contains(&gain) {
            return Err(Error::InvalidArgument(format!(
                "gain is {gain}: expected a finite value in 0..={MAX_GAIN}"
            )));
        }
        let frames = self.transition_frames();
        let r = &mut self.playback.record;
        r.gain_target = gain;
        if r.dynamic_frames == 0 || frames < 1.0 {
            r.gain = gain;
            r.gain_step = 0.0;
        } else {
            r.gain_step = ((gain - r.gain).abs() as f64 / frames) as f32;
        }
        Ok(())
    }

    /// The gain asked for ([`Character::set_gain`]; 1 by default), which the dynamics reach
    /// after the transition.
    pub fn gain_target(&self) -> f32 {
        self.playback.record.gain_target
    }

    /// Model frames of a transition.
    fn transition_frames(&self) -> f64 {
        let rate = self.model.dynamics().map_or(0.0, DynamicsModel::frame_rate);
        f64::from(self.model.playback().transition_seconds) * rate
    }

    /// Sets this character's vertex weights (`[V]`, each 0..=1) multiplying its dynamic offsets
    /// from the next model frame on; `None` goes back to the model's
    /// ([`PlaybackParams::vertex_weights`]). Copies the weights (allocates once, here).
    pub fn set_vertex_weights(&mut self, weights: Option<&[f32]>) -> Result<()> {
        self.playback.weights = match weights {
            Some(w) => {
                check_vertex_weights("vertex weights", w, self.model.num_vertices())?;
                Some(Arc::from(w))
            }
            None => self.model.playback().vertex_weights.clone(),
        };
        Ok(())
    }

    /// The vertex weights in use, if any.
    pub fn vertex_weights(&self) -> Option<&[f32]> {
        self.playback.weights.as_deref()
    }

    /// Level of detail: the decoder runs every `interval`-th model frame (1..=
    /// [`MAX_DECODE_INTERVAL`]; 1, the default, is every frame), the network every frame (its
    /// state stays right), and the frames in between show the last two decodes interpolated
    /// (lagging up to `interval - 1` frames). The next model frame decodes. No effect on a model
    /// without a decoder. On error nothing changes.
    pub fn set_decode_interval(&mut self, interval: u32) -> Result<()> {
        if !(1..=MAX_DECODE_INTERVAL).contains(&interval) {
            return Err(Error::InvalidArgument(format!(
                "decode interval is {interval}, expected 1..={MAX_DECODE_INTERVAL}"
            )));
        }
        let r = &mut self.playback.record;
        r.decode_interval = interval;
        r.frames_since_decode = 0;
        r.decoded_valid = false;
        Ok(())
    }

    /// The decode interval ([`Character::set_decode_interval`]).
    pub fn decode_interval(&self) -> u32 {
        self.playback.record.decode_interval
    }

    /// Switches the dynamic offsets off (fading out over [`PlaybackParams::transition_seconds`],
    /// then the decoder is skipped, the cheapest level of detail) or back on (fading in; the
    /// network kept stepping, so no restart is needed). Before the first dynamic frame it
    /// applies at once.
    pub fn set_dynamics_enabled(&mut self, enabled: bool) {
        let r = &mut self.playback.record;
        r.enabled = enabled;
        if r.dynamic_frames == 0 {
            r.fade = if enabled { 1.0 } else { 0.0 };
        }
    }

    /// True unless the dynamics were switched off ([`Character::set_dynamics_enabled`]).
    pub fn dynamics_enabled(&self) -> bool {
        self.playback.record.enabled
    }

    /// Seconds of engine time since the last model frame ([`Character::advance`]'s accumulator).
    pub fn time_since_model_frame(&self) -> f64 {
        self.playback.record.accumulator
    }
}
