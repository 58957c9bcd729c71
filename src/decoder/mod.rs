//! The CoMA mesh decoder of a dynamics model: an ordered list of stages (dense, reshape,
//! up-sampling, Chebyshev graph convolution, plus activation and batch norm) turning the latent
//! into per-vertex values, with widths checked at construction.
//!
//! An up-sampling stage directly followed by a Chebyshev convolution runs as one fused stage
//! when that does less work ([`ChebConv::upsampled_operator`]): the convolution's dense
//! products then run on the coarse mesh. The stages ([`Decoder`]) are immutable and shared; the ping-pong and Chebyshev buffers
//! ([`DecoderScratch`]) are allocated once per character, so [`Decoder::forward`] never allocates.

pub mod cheb_conv;
pub mod operator;
pub mod upsample;

pub use cheb_conv::ChebConv;
pub use operator::{ChebOperator, UpsampleOperator};
pub use upsample::{check_csr, Upsample};

use crate::error::{Error, Result};
use crate::kernels::aligned::AlignedVec;
use crate::kernels::{DecoderCompute, Kernels};
use crate::network::{Activation, BatchNorm, Dense};
use crate::pool::{Pool, Team};

/// Largest number of values a decoder stage may output (1 GiB of f32), so that a hostile file
/// cannot make the per-character buffers explode.
pub const MAX_VALUES: usize = 1 << 28;

/// One stage of a decoder.
#[derive(Clone, Debug, PartialEq)]
pub enum Stage {
    /// Fully connected layer on the flat vector.
    Dense(Dense),
    /// Element-wise activation.
    Activation(Activation),
    /// Per-channel (or per-value) affine batch normalization.
    BatchNorm(BatchNorm),
    /// Reads the flat vector as `[vertices, channels]`, vertex-major (checked; no data change).
    Reshape {
        /// Vertex count.
        vertices: usize,
        /// Channels per vertex.
        channels: usize,
    },
    /// Sparse up-sampling to a finer mesh.
    Upsample(Upsample),
    /// Chebyshev graph convolution.
    ChebConv(ChebConv),
}

impl Stage {
    /// The stage's type name in a dynamics file.
    pub fn type_name(&self) -> &'static str {
        match self {
            Stage::Dense(_) => "dense",
            Stage::Activation(_) => "activation",
            Stage::BatchNorm(_) => "batch_norm",
            Stage::Reshape { .. } => "reshape",
            Stage::Upsample(_) => "upsample",
            Stage::ChebConv(_) => "cheb_conv",
        }
    }
}

/// Shape bookkeeping of one stage, fixed at construction.
#[derive(Clone, Debug, PartialEq)]
struct Plan {
    input: usize,
    output: usize,
    /// Channels per vertex of the input (used by up-sampling).
    channels: usize,
}

/// An ordered list of decoder stages with checked widths.
#[derive(Clone, Debug, PartialEq)]
pub struct Decoder {
    stages: Vec<Stage>,
    plans: Vec<Plan>,
    input_width: usize,
    output_width: usize,
    max_width: usize,
    scratch_len: usize,
    /// Per stage: for a Chebyshev convolution fused with the up-sampling stage before it, that
    /// up-sampling laid out for the convolution (the up-sampling stage is then skipped).
    upsampled: Vec<Option<UpsampleOperator>>,
    /// Per stage: true when a decode on a team splits it over the threads (decided with the
    /// fusion, [`Decoder::parallel_stages`]).
    large: Vec<bool>,
}

impl Decoder {
    /// Checks each stage against the width flowing into it (the first against `input_width`);
    /// a mismatch names the stage by index.
    pub fn new(input_width: usize, stages: Vec<Stage>) -> Result<Decoder> {
        if input_width == 0 {
            return Err(Error::InvalidArgument("decoder input width must be positive".into()));
        }
        let mut plans = Vec::with_capacity(stages.len());
        let mut width = input_width;
        // Channels per vertex when the signal is known to be [V, C]; None for a flat vector.
        let mut channels: Option<usize> = None;
        for (i, stage) in stages.iter().enumerate() {
            let name = stage.type_name();
            let mismatch = |what: String| {
                Err(Error::Mismatch(format!(
                    "decoder stage {i} ({name}) {what}, but its input has width {width}"
                )))
            };
            let (output, next_channels, in_channels) = match stage {
                Stage::Dense(d) => {
                    if d.inputs() != width {
                        return mismatch(format!("takes width {}", d.inputs()));
                    }
                    (d.outputs(), None, 1)
                }
                Stage::Activation(_) => (width, channels, 1),
                Stage::BatchNorm(b) => {
                    if b.features() != width && Some(b.features()) != channels {
                        return mismatch(format!(
                            "has {} features (neither the width nor the channels per vertex, {channels:?})",
                            b.features()
                        ));
                    }
                    (width, channels, 1)
                }
                Stage::Reshape { vertices, channels: c } => {
                    if vertices.checked_mul(*c) != Some(width) || *c == 0 {
                        return mismatch(format!("reshapes to [{vertices}, {c}]"));
                    }
                    (width, Some(*c), 1)
                }
                Stage::Upsample(u) => {
                    if !width.is_multiple_of(u.from()) {
                        return mismatch(format!("up-samples from {} vertices", u.from()));
                    }
                    let c = width / u.from();
                    if channels.is_some_and(|k| k != c) {
                        return mismatch(format!(
                            "up-samples from {} vertices of {c} channels, not {channels:?}",
                            u.from()
                        ));
                    }
                    (u.to().saturating_mul(c), Some(c), c)
                }
                Stage::ChebConv(conv) => {
                    if conv.vertices().checked_mul(conv.inputs()) != Some(width) {
                        return mismatch(format!("takes [{}, {}]", conv.vertices(), conv.inputs()));
                    }
                    (
                        conv.vertices().saturating_mul(conv.outputs()),
                        Some(conv.outputs()),
                        conv.inputs(),
                    )
                }
            };
            if output > MAX_VALUES {
                return Err(Error::Unsupported(format!(
                    "decoder stage {i} ({name}) outputs {output} values, more than the limit of {MAX_VALUES}"
                )));
            }
            plans.push(Plan { input: width, output, channels: in_channels });
            width = output;
            channels = next_channels;
        }
        let max_width =
            plans.iter().map(|p| p.output).chain([input_width]).max().unwrap_or(input_width);
        let mut decoder = Decoder {
            stages,
            plans,
            input_width,
            output_width: width,
            max_width,
            scratch_len: 0,
            upsampled: Vec::new(),
            large: Vec::new(),
        };
        decoder.plan_fusion();
        Ok(decoder)
    }

    /// Decides which up-sampling + convolution pairs run fused, and sizes the scratch.
    fn plan_fusion(&mut self) {
        let n = self.stages.len();
        self.upsampled = (0..n)
            .map(|i| match (i.checked_sub(1).map(|p| &self.stages[p]), &self.stages[i]) {
                (Some(Stage::Upsample(u)), Stage::ChebConv(c))
                    if self.plans[i - 1].channels == c.inputs() =>
                {
                    c.upsampled_operator(u)
                }
                _ => None,
            })
            .collect();
        self.scratch_len = self
            .stages
            .iter()
            .zip(&self.upsampled)
            .map(|(s, up)| match (s, up) {
                (Stage::ChebConv(c), Some(up)) => c.upsampled_scratch_len(up),
                (Stage::ChebConv(c), None) => c.scratch_len(),
                _ => 0,
            })
            .max()
            .unwrap_or(0);
        self.large = (0..n).map(|i| self.is_large(i)).collect();
    }

    /// Number of Chebyshev convolutions that run fused with the up-sampling before them.
    pub fn fused_upsamplings(&self) -> usize {
        self.upsampled.iter().filter(|u| u.is_some()).count()
    }

    /// The same decoder with its Chebyshev convolutions computing in `compute`
    /// ([`ChebConv::with_compute`]); the other stages are unchanged. Chosen at model load
    /// (`ModelParams::decoder_compute`).
    pub fn with_compute(mut self, compute: DecoderCompute) -> Decoder {
        self.stages = self
            .stages
            .into_iter()
            .map(|s| match s {
                Stage::ChebConv(c) => Stage::ChebConv(c.with_compute(compute)),
                other => other,
            })
            .collect();
        self.plan_fusion();
        self
    }

    /// The stages, in order.
    pub fn stages(&self) -> &[Stage] {
        &self.stages
    }
    /// Width of the latent input.
    pub fn input_width(&self) -> usize {
        self.input_width
    }
    /// Width of the output (3V for a mesh decoder).
    pub fn output_width(&self) -> usize {
        self.output_width
    }

    /// Fresh per-character buffers for [`Decoder::forward`].
    pub fn new_scratch(&self) -> DecoderScratch {
        DecoderScratch {
            ping: AlignedVec::zeros(self.max_width),
            pong: AlignedVec::zeros(self.max_width),
            cheb: AlignedVec::zeros(self.scratch_len),
        }
    }

    /// Decodes `z` (input width) into `out` (output width). Fails without writing when a length
    /// is wrong or `scratch` was made by another decoder.
    pub fn forward(
        &self,
        kernels: &Kernels,
        scratch: &mut DecoderScratch,
        z: &[f32],
        out: &mut [f32],
    ) -> Result<()> {
        self.check_forward(scratch, z, out)?;
        let mut cursor = Cursor::new(scratch, z);
        for i in 0..self.stages.len() {
            self.run_stage(kernels, i, &mut cursor, out, None);
        }
        if self.stages.is_empty() {
            out.copy_from_slice(&cursor.a[..self.output_width]);
        }
        Ok(())
    }

    /// [`Decoder::forward`] on a team of threads (a single character's parallel frame): the
    /// stages before the first large one ([`PARALLEL_ROWS`] or more vertices) run on one thread
    /// beside the team's side work, the large ones in passes split over the team
    /// (`ChebConv::forward_upsampled_with`, `ChebConv::forward_with`). Every value is computed
    /// as in [`Decoder::forward`], so the output has the same bits.
    pub(crate) fn forward_on(
        &self,
        kernels: &Kernels,
        scratch: &mut DecoderScratch,
        z: &[f32],
        out: &mut [f32],
        team: &Team<'_>,
    ) -> Result<()> {
        self.check_forward(scratch, z, out)?;
        let n = self.stages.len();
        let first_large = self.large.iter().position(|&l| l).unwrap_or(n);
        let mut cursor = Cursor::new(scratch, z);
        {
            let (cursor, out) = (&mut cursor, &mut *out);
            team.run_beside(move || {
                for i in 0..first_large {
                    self.run_stage(kernels, i, cursor, out, None);
                }
            });
        }
        for i in first_large..n {
            self.run_stage(kernels, i, &mut cursor, out, Some(team.pool()));
        }
        if n == 0 {
            out.copy_from_slice(&cursor.a[..self.output_width]);
        }
        Ok(())
    }

    /// Number of stages a decode on a team of threads splits over it (the others run on one
    /// thread): Chebyshev convolutions of at least [`PARALLEL_ROWS`] vertices, fused with their
    /// up-sampling or with isolated vertices.
    pub fn parallel_stages(&self) -> usize {
        self.large.iter().filter(|&&l| l).count()
    }

    /// True when stage `i` is a Chebyshev convolution with a parallel form (fused with its
    /// up-sampling, or with isolated vertices) and at least [`PARALLEL_ROWS`] vertices.
    fn is_large(&self, i: usize) -> bool {
        match &self.stages[i] {
            Stage::ChebConv(c) => {
                c.vertices() >= PARALLEL_ROWS
                    && (self.upsampled[i].is_some() || c.has_isolated_vertices())
            }
            _ => false,
        }
    }

    /// The length checks of [`Decoder::forward`].
    fn check_forward(&self, scratch: &DecoderScratch, z: &[f32], out: &[f32]) -> Result<()> {
        if z.len() != self.input_width {
            return Err(Error::Length {
                what: "decoder input".into(),
                expected: self.input_width,
                got: z.len(),
            });
        }
        if out.len() != self.output_width {
            return Err(Error::Length {
                what: "decoder output".into(),
                expected: self.output_width,
                got: out.len(),
            });
        }
        if scratch.ping.len() < self.max_width
            || scratch.pong.len() < self.max_width
            || scratch.cheb.len() < self.scratch_len
        {
            return Err(Error::Mismatch("decoder scratch was made for another decoder".into()));
        }
        Ok(())
    }

    /// Runs stage `i` from `cursor.a` into `cursor.b` (the last stage into `out`) and swaps
    /// them; an up-sampling fused into the next stage is skipped (`a` keeps the coarse signal).
    /// With `pool`, a large Chebyshev convolution runs its passes split over it.
    fn run_stage(
        &self,
        kernels: &Kernels,
        i: usize,
        cursor: &mut Cursor<'_>,
        out: &mut [f32],
        pool: Option<&Pool>,
    ) {
        let n = self.stages.len();
        if i + 1 < n && self.upsampled[i + 1].is_some() {
            return;
        }
        let pool = pool.filter(|_| self.large[i]);
        let (stage, plan) = (&self.stages[i], &self.plans[i]);
        let Cursor { a, b, cheb } = cursor;
        // The last stage writes the caller's buffer directly (no copy of the output).
        let y: &mut [f32] = if i + 1 == n { out } else { &mut b[..plan.output] };
        match (stage, &self.upsampled[i]) {
            (Stage::ChebConv(c), Some(up)) => {
                c.forward_upsampled_with(kernels, up, &a[..self.plans[i - 1].input], cheb, y, pool)
            }
            (Stage::ChebConv(c), None) => c.forward_with(kernels, &a[..plan.input], cheb, y, pool),
            (stage, _) => {
                let x = &a[..plan.input];
                match stage {
                    Stage::Dense(d) => d.forward(kernels, x, y),
                    Stage::Activation(act) => {
                        y.copy_from_slice(x);
                        act.apply(y);
                    }
                    Stage::BatchNorm(bn) => bn.forward(x, y),
                    Stage::Reshape { .. } => y.copy_from_slice(x),
                    Stage::Upsample(u) => u.forward(kernels, x, plan.channels, y),
                    Stage::ChebConv(_) => unreachable!("Chebyshev convolutions matched above"),
                }
            }
        }
        std::mem::swap(a, b);
    }
}

/// Vertices from which a Chebyshev convolution of a parallel decode (a single character's frame
/// with `ModelParams::parallel_step`) runs split over the threads: below it, a pass is too
/// short for the split to pay.
pub const PARALLEL_ROWS: usize = 1024;

/// Where a decode stands: the signal `a` of the last stage, the buffer `b` the next writes, and
/// the Chebyshev buffers.
struct Cursor<'s> {
    a: &'s mut [f32],
    b: &'s mut [f32],
    cheb: &'s mut [f32],
}

impl<'s> Cursor<'s> {
    /// A decode of `z` on `scratch` (lengths checked by [`Decoder::check_forward`]).
    fn new(scratch: &'s mut DecoderScratch, z: &[f32]) -> Cursor<'s> {
        let DecoderScratch { ping, pong, cheb } = scratch;
        ping[..z.len()].copy_from_slice(z);
        Cursor { a: &mut ping[..], b: &mut pong[..], cheb: &mut cheb[..] }
    }
}

/// Per-character buffers of a [`Decoder`]: two ping-pong buffers of the widest stage output and
/// the Chebyshev buffers, each on a cache-line boundary (the kernels' per-vertex rows of 16
/// channels are then whole cache lines).
#[derive(Clone, Debug, PartialEq)]
pub struct DecoderScratch {
    ping: AlignedVec,
    pong: AlignedVec,
    cheb: AlignedVec,
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::kernels::{Csr, Weights};

    #[test]
    fn widths_are_checked_stage_by_stage() {
        let dense = Dense::new(2, 6, Weights::F32(vec![0.5; 12]), None, Activation::Relu).unwrap();
        // Up-sampling 3 -> 4 vertices: fine vertex 3 averages coarse 1 and 2.
        let u = Csr {
            rows: 4,
            cols: 3,
            indptr: vec![0, 1, 2, 3, 5],
            indices: vec![0, 1, 2, 1, 2],
            values: vec![1.0, 1.0, 1.0, 0.5, 0.5],
        };
        let up = Upsample::new(3, 4, u).unwrap();
        let dec = Decoder::new(
            2,
            vec![
                Stage::Dense(dense.clone()),
                Stage::Reshape { vertices: 3, channels: 2 },
                Stage::Upsample(up.clone()),
            ],
        )
        .unwrap();
        assert_eq!(dec.output_width(), 8);
        let mut s = dec.new_scratch();
        let mut out = vec![0.0; 8];
        dec.forward(&Kernels::scalar(), &mut s, &[1.0, 2.0], &mut out).unwrap();
        assert_eq!(out, vec![1.5, 1.5, 1.5, 1.5, 1.5, 1.5, 1.5, 1.5]);
        let e = Decoder::new(
            2,
            vec![Stage::Dense(dense.clone()), Stage::Reshape { vertices: 4, channels: 2 }],
        )
        .unwrap_err()
        .to_string();
        assert!(e.contains("stage 1") && e.contains("reshape") && e.contains("width 6"), "{e}");
        let e = Decoder::new(
            2,
            vec![
                Stage::Dense(dense),
                Stage::Reshape { vertices: 6, channels: 1 },
                Stage::Upsample(up),
            ],
        )
        .unwrap_err()
        .to_string();
        assert!(e.contains("stage 2") && e.contains("upsample"), "{e}");
        assert!(dec.forward(&Kernels::scalar(), &mut s, &[1.0], &mut out).is_err());
    }
}
