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
        let DecoderScratch { ping, pong, cheb } = scratch;
        let (mut a, mut b) = (&mut ping[..], &mut pong[..]);
        a[..self.input_width].copy_from_slice(z);
        let n = self.stages.len();
        for (i, (stage, plan)) in self.stages.iter().zip(&self.plans).enumerate() {
            if i + 1 < n && self.upsampled[i + 1].is_some() {
                // Up-sampling fused into the next stage: `a` keeps the coarse signal.
                continue;
            }
            // The last stage writes the caller's buffer directly (no copy of the output).
            let y: &mut [f32] = if i + 1 == n { &mut *out } else { &mut b[..plan.output] };
            if let (Stage::ChebConv(c), Some(up)) = (stage, &self.upsampled[i]) {
                let coarse = &a[..self.plans[i - 1].input];
                c.forward_upsampled(kernels, up, coarse, cheb, y);
                std::mem::swap(&mut a, &mut b);
                continue;
            }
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
                Stage::ChebConv(c) => c.forward(kernels, x, cheb, y),
            }
            std::mem::swap(&mut a, &mut b);
        }
        if n == 0 {
            out.copy_from_slice(&a[..self.output_width]);
        }
        Ok(())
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
