//! Offline baking of a whole motion through one character, both cores busy.
//!
//! A [`Bake`] steps one character through chunks of frames. Only two of a frame's stages depend
//! on the frames before it: the features (the frame history) and the recurrent network. Given a
//! frame's network output, decoding the dynamic offsets and posing the body depend on nothing
//! else. So [`Bake::run`] goes through a chunk twice:
//!
//! 1. in order, on the calling thread: frame stage 1 (`Character::begin_frame`: history,
//!    features) and the network ([`Character::network_step`] on the frame's features), keeping
//!    every frame's network output;
//! 2. in parallel, on the model's workers ([`crate::model::ModelParams::threads`]): the pose
//!    blend shapes of all the chunk's frames as one product `P [frames, 9(J-1)] pose_dirs`, in
//!    fixed column chunks (the 17 MB of SMPL weights read once per chunk of frames instead of
//!    once per frame; each output is the same FMA chain as the single step's product, see
//!    `Kernels::blend_matmul`); then, over frames, the decoder (on a per-thread
//!    `DecoderScratch`), the output denormalization, the gain, and the rest of the SMPL forward
//!    pass (on a per-thread [`PosedBody`]) into the caller's buffers.
//!
//! Every frame computes exactly what [`Character::step`] computes, with the same kernels and the
//! same summation order, so a bake is bit-identical to stepping the character frame by frame, on
//! any thread count (tests/dynamics/bake.rs). After a chunk the character is left as if it had
//! stepped those frames (frame counter, history, recurrent state, latent, last pose, dynamic
//! offsets and outputs; `Character::finish_bake`, which also re-poses its body once).
//!
//! The gain multiplies every dynamic offset in f32 (`offset * gain`) before it is added to the
//! body, from the first frame: what stepping a character with that gain gives. The bake is the
//! exact model: the game-loop controls of the model's parameters (start-up ramp, vertex weights)
//! are not applied, and teleports are detected as a step detects them.
//!
//! Nothing is allocated by [`Bake::run`]: every buffer is made by [`Bake::new`].

use crate::body::posing::{PosedBody, ShapedBody};
use crate::character::Character;
use crate::decoder::DecoderScratch;
use crate::error::{Error, Result};
use crate::model::Model;
use crate::pool::Parts;
use std::sync::Arc;

/// Columns of the pose blend-shape product per parallel piece (fixed: the pieces never depend on
/// the thread count).
pub const BLEND_COLUMNS: usize = 512;

/// Fewest frames whose pose blend shapes run as one product (fewer: one product per frame; both
/// give the same bits).
pub const BLEND_MIN_FRAMES: usize = 4;

/// One thread's buffers for stage 2 of a chunk.
#[derive(Debug)]
struct Workspace {
    body: PosedBody,
    decoder: Option<DecoderScratch>,
}

/// Bakes a motion through one character in chunks of up to [`Bake::capacity`] frames.
#[derive(Debug)]
pub struct Bake {
    character: Character,
    /// The character's shaped body (the same betas), shared read-only by the workers.
    shape: ShapedBody,
    gain: f32,
    capacity: usize,
    /// Per chunk frame: the network ran (not a start-up frame).
    ran: Vec<bool>,
    /// Per chunk frame: the network output `[capacity, latent width]`.
    latents: Vec<f32>,
    /// The features of the frame being stepped.
    features: Vec<f32>,
    /// One per pool participant.
    workspaces: Vec<Workspace>,
    /// Per chunk frame: the pose feature `[capacity, 9(J-1)]`.
    pose_features: Vec<f32>,
    /// The pose correctives of a chunk, column-piece-major: piece `c` holds `[frames, width_c]`
    /// at `c * frames * BLEND_COLUMNS`.
    blend: Vec<f32>,
    /// Per pool participant: one piece of the pose blend shapes widened to f32,
    /// `[9(J-1), BLEND_COLUMNS]`.
    packed: Vec<f32>,
}

impl Bake {
    /// A bake of a new character of `model` with shape coefficients `betas` (as
    /// [`Character::new`]), dynamic offsets multiplied by `gain`, for chunks of up to `capacity`
    /// frames (at least 1).
    pub fn new(model: Arc<Model>, betas: &[f32], gain: f32, capacity: usize) -> Result<Bake> {
        if !gain.is_finite() {
            return Err(Error::InvalidArgument(format!("gain {gain} is not finite")));
        }
        if capacity == 0 {
            return Err(Error::InvalidArgument("a bake chunk holds at least 1 frame".into()));
        }
        let character = Character::new(Arc::clone(&model), betas)?;
        let shape = ShapedBody::new(model.kernels(), model.body(), character.betas());
        let decoder = model.dynamics().and_then(|d| d.decoder());
        let workspaces = (0..model.threads())
            .map(|_| Workspace {
                body: PosedBody::new(model.body()),
                decoder: decoder.map(|d| d.new_scratch()),
            })
            .collect();
        let pdim = model.body().pose_feature_len();
        let cols = 3 * model.num_vertices();
        Ok(Bake {
            pose_features: vec![0.0; capacity * pdim],
            blend: vec![0.0; cols.div_ceil(BLEND_COLUMNS) * capacity * BLEND_COLUMNS],
            packed: vec![0.0; model.threads() * pdim * BLEND_COLUMNS],
            shape,
            gain,
            capacity,
            ran: vec![false; capacity],
            latents: vec![0.0; capacity * model.latent_width()],
            features: vec![0.0; model.feature_width()],
            workspaces,
            character,
        })
    }

    /// The character being baked: its state is that of having stepped every frame baked so far.
    pub fn character(&self) -> &Character {
        &self.character
    }

    /// Frames one [`Bake::run`] takes at most.
    pub fn capacity(&self) -> usize {
        self.capacity
    }

    /// The gain on the dynamic offsets.
    pub fn gain(&self) -> f32 {
        self.gain
    }

    /// Steps `frames` frames: frame `f` has pose `poses[f * 3J..]` (3 J values) and translation
    /// `transls[3f..3f + 3]`. Writes the posed vertices `[frames, V, 3]` to `vertices`, the dynamic
    /// offsets (times the gain) `[frames, V, 3]` to `offsets` and, when given, the posed joints
    /// `[frames, J, 3]` to `joints`; each frame bit-identical to [`Character::step`]. Every
    /// length and every frame's input is checked first: on error nothing has changed.
    pub fn run(
        &mut self,
        poses: &[f32],
        transls: &[f32],
        frames: usize,
        vertices: &mut [f32],
        offsets: &mut [f32],
        joints: Option<&mut [f32]>,
    ) -> Result<()> {
        let model = Arc::clone(self.character.model());
        let (pose_len, vlen, jlen) =
            (3 * model.num_joints(), 3 * model.num_vertices(), 3 * model.num_joints());
        if frames > self.capacity {
            return Err(Error::InvalidArgument(format!(
                "{frames} frames in one bake chunk; this bake takes at most {}",
                self.capacity
            )));
        }
        let check = |what: &str, expected: usize, got: usize| {
            if expected == got {
                Ok(())
            } else {
                Err(Error::Length { what: format!("bake {what} ({frames} frames)"), expected, got })
            }
        };
        check("poses", frames * pose_len, poses.len())?;
        check("translations", frames * 3, transls.len())?;
        check("vertices", frames * vlen, vertices.len())?;
        check("offsets", frames * vlen, offsets.len())?;
        if let Some(j) = &joints {
            check("joints", frames * jlen, j.len())?;
        }
        for f in 0..frames {
            self.character
                .check_frame(&poses[f * pose_len..(f + 1) * pose_len], &transls[3 * f..3 * f + 3])
                .map_err(|e| frame_error(f, e))?;
        }
        if frames == 0 {
            return Ok(());
        }
        self.sequential(&model, poses, transls, frames)?;
        self.parallel(&model, poses, transls, frames, vertices, offsets, joints);
        self.settle(&model, frames, offsets)
    }

    /// Stage 1 in frame order: history, features and the network of every frame.
    fn sequential(
        &mut self,
        model: &Model,
        poses: &[f32],
        transls: &[f32],
        frames: usize,
    ) -> Result<()> {
        let pose_len = 3 * model.num_joints();
        let lw = model.latent_width();
        let pdim = model.body().pose_feature_len();
        for f in 0..frames {
            let pose = &poses[f * pose_len..(f + 1) * pose_len];
            let ran = self.character.begin_frame(pose, &transls[3 * f..3 * f + 3])?;
            self.ran[f] = ran;
            self.pose_features[f * pdim..(f + 1) * pdim]
                .copy_from_slice(self.character.pose_feature());
            if ran {
                let state = self.character.dynamics_state().expect("a frame that ran has dynamics");
                self.features.copy_from_slice(state.last_input());
                self.character
                    .network_step(&self.features, &mut self.latents[f * lw..(f + 1) * lw])?;
            }
        }
        Ok(())
    }

    /// Stage 2 in parallel over frames: decoder, denormalization, gain, SMPL forward.
    #[allow(clippy::too_many_arguments)]
    fn parallel(
        &mut self,
        model: &Model,
        poses: &[f32],
        transls: &[f32],
        frames: usize,
        vertices: &mut [f32],
        offsets: &mut [f32],
        joints: Option<&mut [f32]>,
    ) {
        let (pose_len, vlen, jlen) =
            (3 * model.num_joints(), 3 * model.num_vertices(), 3 * model.num_joints());
        let lw = model.latent_width();
        let (kernels, body) = (model.kernels(), model.body());
        let dynamics = model.dynamics();
        let norm = dynamics.and_then(|d| d.output_normalization());
        let decoder = dynamics.and_then(|d| d.decoder());
        let batched = frames >= BLEND_MIN_FRAMES;
        if batched {
            self.pose_correctives(model, frames);
        }
        let cols = vlen;
        let pieces = cols.div_ceil(BLEND_COLUMNS);
        let stride = frames * BLEND_COLUMNS;
        let blend = &self.blend[..pieces * stride];
        let (shape, gain, ran, latents) = (&self.shape, self.gain, &self.ran, &self.latents);
        let has_joints = joints.is_some();
        let mut no_joints: [f32; 0] = [];
        let joints = joints.unwrap_or(&mut no_joints);
        let ws = Parts::new(&mut self.workspaces, 1);
        let verts_p = Parts::new(&mut vertices[..frames * vlen], vlen);
        let offs_p = Parts::new(&mut offsets[..frames * vlen], vlen);
        let joints_p = Parts::new(joints, jlen);
        model.workers().run(frames, &|participant, f| {
            // SAFETY: the pool runs each frame index once and each participant id on one thread,
            // so these parts are borrowed by this call alone.
            let (w, v, o, j) = unsafe {
                (&mut ws.get(participant)[0], verts_p.get(f), offs_p.get(f), joints_p.get(f))
            };
            if ran[f] {
                let latent = &latents[f * lw..(f + 1) * lw];
                match (decoder, w.decoder.as_mut()) {
                    (Some(d), Some(scratch)) => {
                        d.forward(kernels, scratch, latent, o).expect("lengths checked at load")
                    }
                    _ => o.copy_from_slice(latent),
                }
                if let Some(n) = norm {
                    for ((yi, m), s) in o.iter_mut().zip(&n.mean).zip(&n.std) {
                        *yi = *yi * s + m;
                    }
                }
                for yi in o.iter_mut() {
                    *yi *= gain;
                }
            } else {
                o.fill(0.0);
            }
            let pose = &poses[f * pose_len..(f + 1) * pose_len];
            let t = [transls[3 * f], transls[3 * f + 1], transls[3 * f + 2]];
            if batched {
                // The same stages as `PosedBody::pose`, with the correctives from the product.
                w.body.set_pose(pose);
                let rest = w.body.rest_offsets_mut();
                for c in 0..pieces {
                    let c0 = c * BLEND_COLUMNS;
                    let width = BLEND_COLUMNS.min(cols - c0);
                    let at = c * stride + f * width;
                    rest[c0..c0 + width].copy_from_slice(&blend[at..at + width]);
                }
                w.body.finish(kernels, body, shape, Some(o), t);
                v.copy_from_slice(w.body.vertices());
            } else {
                v.copy_from_slice(w.body.pose(kernels, body, shape, pose, t, Some(o)));
            }

            if has_joints {
                j.copy_from_slice(w.body.joints());
            }
        });
    }

    /// The pose correctives of the chunk's `frames` frames as one product over fixed column
    /// pieces (in parallel), into `blend`.
    fn pose_correctives(&mut self, model: &Model, frames: usize) {
        let (kernels, body) = (model.kernels(), model.body());
        let pdim = body.pose_feature_len();
        let cols = 3 * model.num_vertices();
        let stride = frames * BLEND_COLUMNS;
        let pieces = cols.div_ceil(BLEND_COLUMNS);
        let packed = Parts::new(&mut self.packed, pdim * BLEND_COLUMNS);
        let blend = Parts::new(&mut self.blend[..pieces * stride], stride);
        let pf = &self.pose_features[..frames * pdim];
        model.workers().run(pieces, &|participant, c| {
            let c0 = c * BLEND_COLUMNS;
            let w = BLEND_COLUMNS.min(cols - c0);
            // SAFETY: a participant id belongs to one thread during a run, and the pool runs
            // each piece index once.
            let (buf, y) = unsafe { (packed.get(participant), blend.get(c)) };
            let (buf, y) = (&mut buf[..pdim * w], &mut y[..frames * w]);
            body.pose_dirs.widen_columns(cols, c0, w, buf);
            kernels.blend_matmul(pf, frames, pdim, buf, w, y);
        });
    }

    /// Leaves the character as if it had stepped the chunk: the chunk's frame count, the last
    /// network output, the last two frames' offsets, the body posed at the last frame.
    fn settle(&mut self, model: &Model, frames: usize, offsets: &[f32]) -> Result<()> {
        let lw = model.latent_width();
        let vlen = 3 * model.num_vertices();
        let c = &mut self.character;
        let has_decoder = model.dynamics().and_then(|d| d.decoder()).is_some();
        let last_ran = (0..frames).rev().find(|&f| self.ran[f]);
        let latent: Option<&[f32]> = match (last_ran, c.dynamics_state()) {
            // With a decoder the character's latent is the network output of its last frame
            // that ran; without one it copies the state's latent, which the network leaves.
            (Some(f), Some(_)) if has_decoder => Some(&self.latents[f * lw..(f + 1) * lw]),
            (Some(_), Some(_)) => None,
            _ => Some(&[]),
        };
        let dynamic_frames = self.ran[..frames].iter().filter(|&&r| r).count() as u64;
        let last = &offsets[(frames - 1) * vlen..frames * vlen];
        let prev = (frames > 1).then(|| &offsets[(frames - 2) * vlen..(frames - 1) * vlen]);
        c.finish_bake(frames as u64, dynamic_frames, latent, last, prev);
        Ok(())
    }
}

fn frame_error(frame: usize, e: Error) -> Error {
    match e {
        Error::InvalidArgument(m) => Error::InvalidArgument(format!("bake frame {frame}: {m}")),
        Error::NonFinite { what, index, value } => {
            Error::NonFinite { what: format!("bake frame {frame} {what}"), index, value }
        }
        Error::Length { what, expected, got } => {
            Error::Length { what: format!("bake frame {frame} {what}"), expected, got }
        }
        other => other,
    }
}
