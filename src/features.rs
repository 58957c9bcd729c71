//! The per-frame input features of a dynamics model (docs/FORMAT.md, section 2.2) and the frame
//! history they need (the last three frames' poses and translations), with the start-up policies of
//! section 2.3.
//!
//! Two families of blocks exist:
//!
//! - the research code's blocks, reproduced exactly, quirks included (un-normalized `vec(dq) a / dt`
//!   angular velocity without quaternion sign correction, root terms `d / 60` and `2 d / 3600`), so
//!   that checkpoints trained with it run number for number;
//! - correct-formula blocks for new models: unit, sign-consistent quaternions and physical units.
//!
//! Features are computed in f64 (they are a few hundred numbers) and written as f32. The spec
//! ([`FeatureSet`]) is immutable and shared by all characters of a model; the history
//! ([`FrameHistory`]) is per character. Neither allocates per frame.

use crate::body::rotation;
use crate::error::{check_input, Error, Result};

/// How the first frames of a stream are handled (FORMAT.md, section 2.3).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Startup {
    /// Frames 0 and 1 only fill the history and produce no features; frame 2 is the first with
    /// complete features (the research code dropped frames 0 and 1 in training).
    Research,
    /// Frame 0 fills the whole history with copies of itself (velocities and accelerations start at
    /// zero); every frame, frame 0 included, has complete features.
    RepeatFirst,
}

impl Startup {
    /// The policy's name in a dynamics file (`"research"`, `"repeat_first"`).
    pub fn name(self) -> &'static str {
        match self {
            Startup::Research => "research",
            Startup::RepeatFirst => "repeat_first",
        }
    }
    /// The policy named `name` in a dynamics file, if it is one.
    pub fn from_name(name: &str) -> Option<Startup> {
        match name {
            "research" => Some(Startup::Research),
            "repeat_first" => Some(Startup::RepeatFirst),
            _ => None,
        }
    }
}

/// Number of frames the history holds: frame n and the two before it.
pub const HISTORY_FRAMES: usize = 3;

/// The last three frames' poses (J axis-angle triples each) and root translations of one character.
///
/// Slot 0 is frame n-2, slot 1 frame n-1, slot 2 frame n (the newest). The buffers are sized once at
/// construction; [`FrameHistory::push`] only copies into them.
#[derive(Clone, Debug, PartialEq)]
pub struct FrameHistory {
    num_joints: usize,
    startup: Startup,
    /// `HISTORY_FRAMES` slots of `3 * num_joints` pose numbers, then `HISTORY_FRAMES` slots of 3
    /// translation numbers: one flat buffer so that it can be saved and restored as a slice.
    values: Vec<f32>,
    frames: u64,
}

impl FrameHistory {
    /// An empty history for poses of `num_joints` joints under the given start-up policy.
    pub fn new(num_joints: usize, startup: Startup) -> Self {
        FrameHistory {
            num_joints,
            startup,
            values: vec![0.0; Self::values_len(num_joints)],
            frames: 0,
        }
    }

    /// Length of [`FrameHistory::values`] for `num_joints` joints.
    pub const fn values_len(num_joints: usize) -> usize {
        HISTORY_FRAMES * (3 * num_joints + 3)
    }

    /// Joints per pose.
    pub fn num_joints(&self) -> usize {
        self.num_joints
    }

    /// The start-up policy.
    pub fn startup(&self) -> Startup {
        self.startup
    }

    /// Frames pushed since construction or the last [`FrameHistory::reset`].
    pub fn frames_pushed(&self) -> u64 {
        self.frames
    }

    /// True when the newest frame has complete features under the start-up policy (always after
    /// the first push for [`Startup::RepeatFirst`], from the third push on for [`Startup::Research`]).
    pub fn is_complete(&self) -> bool {
        match self.startup {
            Startup::Research => self.frames >= HISTORY_FRAMES as u64,
            Startup::RepeatFirst => self.frames >= 1,
        }
    }

    /// Appends a frame (pose: `3 * num_joints` axis-angle numbers, transl: 3 metres) and returns
    /// [`FrameHistory::is_complete`]. Validates lengths and finiteness before changing anything, so
    /// a failed call leaves the history untouched.
    pub fn push(&mut self, pose: &[f32], transl: &[f32]) -> Result<bool> {
        let p = 3 * self.num_joints;
        check_input("pose", pose, p)?;
        check_input("transl", transl, 3)?;
        let (poses, transls) = self.values.split_at_mut(HISTORY_FRAMES * p);
        if self.frames == 0 && self.startup == Startup::RepeatFirst {
            for s in 0..HISTORY_FRAMES {
                poses[s * p..(s + 1) * p].copy_from_slice(pose);
                transls[s * 3..(s + 1) * 3].copy_from_slice(transl);
            }
        } else {
            poses.copy_within(p.., 0);
            transls.copy_within(3.., 0);
            poses[(HISTORY_FRAMES - 1) * p..].copy_from_slice(pose);
            transls[(HISTORY_FRAMES - 1) * 3..].copy_from_slice(transl);
        }
        self.frames = self.frames.saturating_add(1);
        Ok(self.is_complete())
    }

    /// Forgets every frame: the next push is frame 0 again.
    pub fn reset(&mut self) {
        self.values.fill(0.0);
        self.frames = 0;
    }

    /// The pose of frame `n - lag` (`lag` 0, 1 or 2).
    ///
    /// # Panics
    /// If `lag > 2`.
    pub fn pose(&self, lag: usize) -> &[f32] {
        let p = 3 * self.num_joints;
        let s = HISTORY_FRAMES - 1 - lag;
        &self.values[s * p..(s + 1) * p]
    }

    /// The root translation of frame `n - lag` (`lag` 0, 1 or 2).
    ///
    /// # Panics
    /// If `lag > 2`.
    pub fn transl(&self, lag: usize) -> [f32; 3] {
        let base = HISTORY_FRAMES * 3 * self.num_joints + (HISTORY_FRAMES - 1 - lag) * 3;
        [self.values[base], self.values[base + 1], self.values[base + 2]]
    }

    /// The whole history as one flat slice (for state blobs): three poses oldest first, then three
    /// translations oldest first.
    pub fn values(&self) -> &[f32] {
        &self.values
    }

    /// Restores a history saved with [`FrameHistory::values`] and [`FrameHistory::frames_pushed`].
    /// Checks everything before changing anything.
    pub fn restore(&mut self, frames_pushed: u64, values: &[f32]) -> Result<()> {
        check_input("frame history", values, self.values.len())?;
        self.values.copy_from_slice(values);
        self.frames = frames_pushed;
        Ok(())
    }
}

/// One block of the input features (FORMAT.md, section 2.2), with its parameters resolved
/// (`dt` in seconds, already defaulted to `1 / frame_rate`).
#[derive(Clone, Debug, PartialEq)]
pub enum FeatureBlock {
    /// The research code's angular velocity of joints `0..joints`: `vec(dq) a / dt` with
    /// `dq = q_n conj(q_{n-1})`, `a = 2 atan2(|vec dq|, w dq)`, not normalized, no sign fix.
    ResearchAngularVelocity {
        /// Number of joints, from joint 0.
        joints: usize,
        /// Seconds per frame.
        dt: f64,
    },
    /// The research code's root terms: `d / divisor`, then `2 d / divisor^2`, with
    /// `d = transl_n - transl_{n-1}`.
    ResearchRootTerms {
        /// The divisor (60 in the research code).
        divisor: f64,
    },
    /// The research code's angular acceleration: `(w_n - w_{n-1}) / dt` of the research angular
    /// velocity `w`.
    ResearchAngularAcceleration {
        /// Number of joints, from joint 0.
        joints: usize,
        /// Seconds per frame.
        dt: f64,
    },
    /// The axis-angle numbers of the listed joints at frame n.
    PoseAxisAngle {
        /// Pose joint indices.
        joints: Vec<usize>,
    },
    /// The SMPL pose feature `R_j - I` for joints `1..J`, row-major, as the body computes it.
    PoseFeature,
    /// The character's first `count` shape coefficients (missing ones are zero).
    Betas {
        /// Number of coefficients.
        count: usize,
    },
    /// Root linear velocity `(transl_n - transl_{n-1}) / dt`, metres per second.
    RootVelocity {
        /// Seconds per frame.
        dt: f64,
    },
    /// Root linear acceleration `(transl_n - 2 transl_{n-1} + transl_{n-2}) / dt^2`.
    RootAcceleration {
        /// Seconds per frame.
        dt: f64,
    },
    /// Angular velocity of the listed joints by the correct formula: the rotation vector of
    /// `q_n conj(q_{n-1})` (unit quaternions, sign-fixed to `w >= 0`) per second.
    AngularVelocity {
        /// Pose joint indices.
        joints: Vec<usize>,
        /// Seconds per frame.
        dt: f64,
    },
    /// `(omega_n - omega_{n-1}) / dt` of [`FeatureBlock::AngularVelocity`].
    AngularAcceleration {
        /// Pose joint indices.
        joints: Vec<usize>,
        /// Seconds per frame.
        dt: f64,
    },
}

impl FeatureBlock {
    /// The block's type name in a dynamics file.
    pub fn type_name(&self) -> &'static str {
        match self {
            FeatureBlock::ResearchAngularVelocity { .. } => "research_angular_velocity",
            FeatureBlock::ResearchRootTerms { .. } => "research_root_terms",
            FeatureBlock::ResearchAngularAcceleration { .. } => "research_angular_acceleration",
            FeatureBlock::PoseAxisAngle { .. } => "pose_axis_angle",
            FeatureBlock::PoseFeature => "pose_feature",
            FeatureBlock::Betas { .. } => "betas",
            FeatureBlock::RootVelocity { .. } => "root_velocity",
            FeatureBlock::RootAcceleration { .. } => "root_acceleration",
            FeatureBlock::AngularVelocity { .. } => "angular_velocity",
            FeatureBlock::AngularAcceleration { .. } => "angular_acceleration",
        }
    }

    /// Number of values the block writes, for poses of `num_joints` joints.
    pub fn width(&self, num_joints: usize) -> usize {
        match self {
            FeatureBlock::ResearchAngularVelocity { joints, .. }
            | FeatureBlock::ResearchAngularAcceleration { joints, .. } => 3 * joints,
            FeatureBlock::ResearchRootTerms { .. } => 6,
            FeatureBlock::PoseAxisAngle { joints }
            | FeatureBlock::AngularVelocity { joints, .. }
            | FeatureBlock::AngularAcceleration { joints, .. } => 3 * joints.len(),
            FeatureBlock::PoseFeature => 9 * num_joints.saturating_sub(1),
            FeatureBlock::Betas { count } => *count,
            FeatureBlock::RootVelocity { .. } | FeatureBlock::RootAcceleration { .. } => 3,
        }
    }

    /// Checks the block's parameters against poses of `num_joints` joints; `index` names the block
    /// in the error.
    fn validate(&self, index: usize, num_joints: usize) -> Result<()> {
        let name = self.type_name();
        let bad = |problem: String| {
            Err(Error::InvalidArgument(format!("feature block {index} ({name}): {problem}")))
        };
        let check_dt = |dt: f64| -> Result<()> {
            if dt.is_finite() && dt > 0.0 {
                Ok(())
            } else {
                bad(format!("dt must be a positive number, got {dt}"))
            }
        };
        let check_list = |joints: &[usize]| -> Result<()> {
            if joints.is_empty() {
                return bad("the joint list is empty".into());
            }
            match joints.iter().find(|&&j| j >= num_joints) {
                Some(j) => {
                    bad(format!("joint {j} out of range (the pose has {num_joints} joints)"))
                }
                None => Ok(()),
            }
        };
        match self {
            FeatureBlock::ResearchAngularVelocity { joints, dt }
            | FeatureBlock::ResearchAngularAcceleration { joints, dt } => {
                if *joints == 0 || *joints > num_joints {
                    return bad(format!(
                        "joint count {joints} must be between 1 and the pose's {num_joints} joints"
                    ));
                }
                check_dt(*dt)
            }
            FeatureBlock::ResearchRootTerms { divisor } => {
                if divisor.is_finite() && *divisor != 0.0 {
                    Ok(())
                } else {
                    bad(format!("divisor must be a non-zero number, got {divisor}"))
                }
            }
            FeatureBlock::PoseAxisAngle { joints } => check_list(joints),
            FeatureBlock::AngularVelocity { joints, dt }
            | FeatureBlock::AngularAcceleration { joints, dt } => {
                check_list(joints)?;
                check_dt(*dt)
            }
            FeatureBlock::PoseFeature => {
                if num_joints < 2 {
                    bad(format!("needs at least 2 joints, the pose has {num_joints}"))
                } else {
                    Ok(())
                }
            }
            FeatureBlock::Betas { count } => {
                if *count == 0 {
                    bad("count must be at least 1".into())
                } else {
                    Ok(())
                }
            }
            FeatureBlock::RootVelocity { dt } | FeatureBlock::RootAcceleration { dt } => {
                check_dt(*dt)
            }
        }
    }
}

/// The ordered feature blocks of a dynamics model, for poses of a fixed number of joints.
#[derive(Clone, Debug, PartialEq)]
pub struct FeatureSet {
    blocks: Vec<FeatureBlock>,
    num_joints: usize,
    width: usize,
}

impl FeatureSet {
    /// Checks the blocks (joint indices, dt, counts) against poses of `num_joints` joints.
    pub fn new(blocks: Vec<FeatureBlock>, num_joints: usize) -> Result<Self> {
        if blocks.is_empty() {
            return Err(Error::InvalidArgument("the feature block list is empty".into()));
        }
        for (i, b) in blocks.iter().enumerate() {
            b.validate(i, num_joints)?;
        }
        let width = blocks.iter().map(|b| b.width(num_joints)).sum();
        Ok(FeatureSet { blocks, num_joints, width })
    }

    /// The research code's 204 features (22 joints at 60 fps): angular velocity, root terms,
    /// angular acceleration, axis-angle pose of joints 0..22.
    pub fn research(num_joints: usize) -> Result<Self> {
        let dt = 1.0 / 60.0;
        FeatureSet::new(
            vec![
                FeatureBlock::ResearchAngularVelocity { joints: 22, dt },
                FeatureBlock::ResearchRootTerms { divisor: 60.0 },
                FeatureBlock::ResearchAngularAcceleration { joints: 22, dt },
                FeatureBlock::PoseAxisAngle { joints: (0..22).collect() },
            ],
            num_joints,
        )
    }

    /// The blocks, in order.
    pub fn blocks(&self) -> &[FeatureBlock] {
        &self.blocks
    }

    /// Total number of feature values.
    pub fn width(&self) -> usize {
        self.width
    }

    /// Joints per pose.
    pub fn num_joints(&self) -> usize {
        self.num_joints
    }

    /// True when a block reads the character's shape coefficients.
    pub fn uses_betas(&self) -> bool {
        self.blocks.iter().any(|b| matches!(b, FeatureBlock::Betas { .. }))
    }

    /// Writes the features of the history's newest frame into `out` (length [`FeatureSet::width`]).
    /// `betas` are the character's shape coefficients (only read by a `betas` block; missing ones
    /// are zero). Fails, without writing, when the history has another joint count, is not yet
    /// complete under its start-up policy, or `out` has the wrong length.
    pub fn compute(&self, history: &FrameHistory, betas: &[f32], out: &mut [f32]) -> Result<()> {
        if history.num_joints() != self.num_joints {
            return Err(Error::Mismatch(format!(
                "frame history holds poses of {} joints, the features need {}",
                history.num_joints(),
                self.num_joints
            )));
        }
        if !history.is_complete() {
            return Err(Error::InvalidArgument(format!(
                "feature history incomplete: {} frame(s) pushed under the {} start-up policy",
                history.frames_pushed(),
                history.startup().name()
            )));
        }
        if out.len() != self.width {
            return Err(Error::Length {
                what: "features".into(),
                expected: self.width,
                got: out.len(),
            });
        }
        let mut at = 0;
        for block in &self.blocks {
            let w = block.width(self.num_joints);
            write_block(block, history, betas, &mut out[at..at + w]);
            at += w;
        }
        Ok(())
    }
}

/// The axis-angle triple of joint `j` in a pose, widened to f64.
#[inline]
fn joint(pose: &[f32], j: usize) -> [f64; 3] {
    [pose[3 * j] as f64, pose[3 * j + 1] as f64, pose[3 * j + 2] as f64]
}

fn write_block(block: &FeatureBlock, h: &FrameHistory, betas: &[f32], out: &mut [f32]) {
    let (p0, p1, p2) = (h.pose(0), h.pose(1), h.pose(2));
    let t = |lag: usize| h.transl(lag).map(|v| v as f64);
    match block {
        FeatureBlock::ResearchAngularVelocity { joints, dt } => {
            for j in 0..*joints {
                let w = research_angular_velocity(joint(p1, j), joint(p0, j), *dt);
                write3(out, j, w);
            }
        }
        FeatureBlock::ResearchRootTerms { divisor } => {
            let (t0, t1) = (t(0), t(1));
            for c in 0..3 {
                let d = t0[c] - t1[c];
                out[c] = (d / divisor) as f32;
                out[3 + c] = (2.0 * d / (divisor * divisor)) as f32;
            }
        }
        FeatureBlock::ResearchAngularAcceleration { joints, dt } => {
            for j in 0..*joints {
                let wn = research_angular_velocity(joint(p1, j), joint(p0, j), *dt);
                let wp = research_angular_velocity(joint(p2, j), joint(p1, j), *dt);
                write3(out, j, [0, 1, 2].map(|c| (wn[c] - wp[c]) / dt));
            }
        }
        FeatureBlock::PoseAxisAngle { joints } => {
            for (k, &j) in joints.iter().enumerate() {
                out[3 * k..3 * k + 3].copy_from_slice(&p0[3 * j..3 * j + 3]);
            }
        }
        FeatureBlock::PoseFeature => {
            // Exactly the body's pose feature (smplx Rodrigues, f64 per joint).
            for (j, o) in (1..h.num_joints()).zip(out.chunks_exact_mut(9)) {
                let r = rotation::rodrigues([p0[3 * j], p0[3 * j + 1], p0[3 * j + 2]]);
                for (k, v) in o.iter_mut().enumerate() {
                    *v = (r[k] - rotation::IDENTITY[k]) as f32;
                }
            }
        }
        FeatureBlock::Betas { count } => {
            let n = (*count).min(betas.len());
            out[..n].copy_from_slice(&betas[..n]);
            out[n..].fill(0.0);
        }
        FeatureBlock::RootVelocity { dt } => {
            let (t0, t1) = (t(0), t(1));
            for c in 0..3 {
                out[c] = ((t0[c] - t1[c]) / dt) as f32;
            }
        }
        FeatureBlock::RootAcceleration { dt } => {
            let (t0, t1, t2) = (t(0), t(1), t(2));
            for c in 0..3 {
                out[c] = ((t0[c] - 2.0 * t1[c] + t2[c]) / (dt * dt)) as f32;
            }
        }
        FeatureBlock::AngularVelocity { joints, dt } => {
            for (k, &j) in joints.iter().enumerate() {
                write3(out, k, angular_velocity(joint(p1, j), joint(p0, j), *dt));
            }
        }
        FeatureBlock::AngularAcceleration { joints, dt } => {
            for (k, &j) in joints.iter().enumerate() {
                let wn = angular_velocity(joint(p1, j), joint(p0, j), *dt);
                let wp = angular_velocity(joint(p2, j), joint(p1, j), *dt);
                write3(out, k, [0, 1, 2].map(|c| (wn[c] - wp[c]) / dt));
            }
        }
    }
}

#[inline]
fn write3(out: &mut [f32], k: usize, v: [f64; 3]) {
    for c in 0..3 {
        out[3 * k + c] = v[c] as f32;
    }
}

/// A quaternion `[w, x, y, z]`.
pub type Quat = [f64; 4];

/// The unit quaternion (w first) of an axis-angle vector; the zero vector gives the identity.
/// Accurate for tiny angles (uses the series of `sin(theta/2) / theta`).
pub fn quat_from_axis_angle(r: [f64; 3]) -> Quat {
    let theta = (r[0] * r[0] + r[1] * r[1] + r[2] * r[2]).sqrt();
    let s = if theta < 1e-6 { 0.5 - theta * theta / 48.0 } else { (0.5 * theta).sin() / theta };
    [(0.5 * theta).cos(), s * r[0], s * r[1], s * r[2]]
}

/// The Hamilton product `a b` of quaternions (w first).
pub fn quat_mul(a: Quat, b: Quat) -> Quat {
    [
        a[0] * b[0] - a[1] * b[1] - a[2] * b[2] - a[3] * b[3],
        a[0] * b[1] + a[1] * b[0] + a[2] * b[3] - a[3] * b[2],
        a[0] * b[2] - a[1] * b[3] + a[2] * b[0] + a[3] * b[1],
        a[0] * b[3] + a[1] * b[2] - a[2] * b[1] + a[3] * b[0],
    ]
}

/// The conjugate `[w, -x, -y, -z]`.
pub fn quat_conj(q: Quat) -> Quat {
    [q[0], -q[1], -q[2], -q[3]]
}

/// `q_to conj(q_from)` of the unit quaternions of two axis-angle vectors.
fn relative_rotation(from: [f64; 3], to: [f64; 3]) -> Quat {
    quat_mul(quat_from_axis_angle(to), quat_conj(quat_from_axis_angle(from)))
}

/// The research code's angular velocity between two axis-angle vectors (frame n-1, frame n):
/// `vec(dq) * a / dt`, `a = 2 atan2(|vec dq|, w dq)`, `vec(dq)` not normalized and no sign fix,
/// so its magnitude is `sin(a/2) a / dt`.
pub fn research_angular_velocity(from: [f64; 3], to: [f64; 3], dt: f64) -> [f64; 3] {
    let dq = relative_rotation(from, to);
    let v = (dq[1] * dq[1] + dq[2] * dq[2] + dq[3] * dq[3]).sqrt();
    let a = 2.0 * v.atan2(dq[0]);
    [dq[1] * a / dt, dq[2] * a / dt, dq[3] * a / dt]
}

/// The angular velocity (rad/s, rotation vector of the relative rotation) between two axis-angle
/// vectors (frame n-1, frame n): `log(q_n conj(q_{n-1})) * 2 / dt`, sign-fixed to `w >= 0` so the
/// shortest rotation is taken and `q` / `-q` give the same result.
pub fn angular_velocity(from: [f64; 3], to: [f64; 3], dt: f64) -> [f64; 3] {
    let mut dq = relative_rotation(from, to);
    if dq[0] < 0.0 {
        dq = dq.map(|c| -c);
    }
    let s = (dq[1] * dq[1] + dq[2] * dq[2] + dq[3] * dq[3]).sqrt();
    // 2 atan2(s, w) / s, with its limit 2 / w for s -> 0 (w is then about 1).
    let f = if s < 1e-12 { 2.0 / dq[0] } else { 2.0 * s.atan2(dq[0]) / s };
    [dq[1] * f / dt, dq[2] * f / dt, dq[3] * f / dt]
}

#[cfg(test)]
mod tests {
    use super::*;

    const DT: f64 = 1.0 / 60.0;

    fn norm(v: [f64; 3]) -> f64 {
        (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt()
    }

    #[test]
    fn constant_angular_velocity_about_an_axis_gives_that_omega() {
        let axis = {
            let a = [0.3, -0.5, 0.8];
            let n = norm(a);
            a.map(|c| c / n)
        };
        let omega = 2.5; // rad/s
                         // Start from a generic orientation; the relative rotation over one frame is about `axis`.
        let start = [0.4, 1.1, -0.7];
        let q0 = quat_from_axis_angle(start);
        let step = quat_from_axis_angle(axis.map(|c| c * omega * DT));
        let q1 = quat_mul(step, q0);
        let to = axis_angle_of(q1);
        let w = angular_velocity(start, to, DT);
        for c in 0..3 {
            assert!((w[c] - axis[c] * omega).abs() < 1e-9, "{w:?}");
        }
        // The research quirk: magnitude sin(a/2) a / dt instead of a / dt.
        let r = research_angular_velocity(start, to, DT);
        let a = omega * DT;
        let expected = (a / 2.0).sin() * a / DT;
        assert!((norm(r) - expected).abs() < 1e-9, "{} vs {expected}", norm(r));
    }

    /// Axis-angle of a unit quaternion (for building test inputs).
    fn axis_angle_of(q: Quat) -> [f64; 3] {
        let s = (q[1] * q[1] + q[2] * q[2] + q[3] * q[3]).sqrt();
        let a = 2.0 * s.atan2(q[0]);
        [q[1] / s * a, q[2] / s * a, q[3] / s * a]
    }

    #[test]
    fn quaternion_sign_flip_does_not_change_angular_velocity() {
        // (0, 3.0, 0) and (0, 3.0 - 2 pi, 0) are the same rotation with opposite quaternions.
        let a = [0.0, 3.0, 0.0];
        let a_flipped = [0.0, 3.0 - 2.0 * std::f64::consts::PI, 0.0];
        let b = [0.0, 3.05, 0.0];
        let w1 = angular_velocity(a, b, DT);
        let w2 = angular_velocity(a_flipped, b, DT);
        for c in 0..3 {
            assert!((w1[c] - w2[c]).abs() < 1e-9, "{w1:?} {w2:?}");
        }
        assert!((w1[1] - 0.05 / DT).abs() < 1e-8, "{w1:?}");
        // Crossing pi: 3.1 -> 3.2 rad about y is a 0.1 rad step, whichever way it is written.
        let w3 = angular_velocity([0.0, 3.1, 0.0], [0.0, 3.2, 0.0], DT);
        assert!((w3[1] - 0.1 / DT).abs() < 1e-8, "{w3:?}");
    }

    #[test]
    fn zero_motion_gives_zero_velocity_and_acceleration() {
        let pose = [0.2f32, -0.4, 1.3, 0.0, 0.0, 0.0];
        let transl = [0.1f32, 0.9, -0.3];
        let set = FeatureSet::new(
            vec![
                FeatureBlock::AngularVelocity { joints: vec![0, 1], dt: DT },
                FeatureBlock::AngularAcceleration { joints: vec![0, 1], dt: DT },
                FeatureBlock::RootVelocity { dt: DT },
                FeatureBlock::RootAcceleration { dt: DT },
                FeatureBlock::ResearchAngularVelocity { joints: 2, dt: DT },
                FeatureBlock::ResearchRootTerms { divisor: 60.0 },
                FeatureBlock::ResearchAngularAcceleration { joints: 2, dt: DT },
            ],
            2,
        )
        .unwrap();
        let mut h = FrameHistory::new(2, Startup::Research);
        let mut out = vec![1.0f32; set.width()];
        for _ in 0..3 {
            h.push(&pose, &transl).unwrap();
        }
        set.compute(&h, &[], &mut out).unwrap();
        assert!(out.iter().all(|&v| v.abs() < 1e-12), "{out:?}");
    }

    #[test]
    fn root_velocity_and_acceleration_are_physical() {
        let set = FeatureSet::new(
            vec![FeatureBlock::RootVelocity { dt: DT }, FeatureBlock::RootAcceleration { dt: DT }],
            1,
        )
        .unwrap();
        let mut h = FrameHistory::new(1, Startup::Research);
        let pose = [0.0f32; 3];
        // x(t) = 0.5 a t^2 with a = 2 m/s^2, frames at t = 1, 2, 3 (in units of dt).
        for n in 1..=3 {
            let t = n as f64 * DT;
            h.push(&pose, &[(t * t) as f32, 0.0, 0.0]).unwrap();
        }
        let mut out = [0.0f32; 6];
        set.compute(&h, &[], &mut out).unwrap();
        // Backward difference of x at t = 3 dt: (9 - 4) dt = 5 dt.
        assert!((out[0] as f64 - 5.0 * DT).abs() < 1e-4, "{out:?}");
        // f32 storage of positions limits the second difference's precision.
        assert!((out[3] as f64 - 2.0).abs() < 2e-2, "{out:?}");
    }

    #[test]
    fn startup_policies() {
        let set = FeatureSet::new(vec![FeatureBlock::RootVelocity { dt: 1.0 }], 1).unwrap();
        let pose = [0.0f32; 3];
        let mut out = [0.0f32; 3];

        let mut h = FrameHistory::new(1, Startup::Research);
        assert!(!h.push(&pose, &[1.0, 0.0, 0.0]).unwrap());
        assert!(set.compute(&h, &[], &mut out).is_err());
        assert!(!h.push(&pose, &[2.0, 0.0, 0.0]).unwrap());
        assert!(h.push(&pose, &[4.0, 0.0, 0.0]).unwrap());
        set.compute(&h, &[], &mut out).unwrap();
        assert_eq!(out, [2.0, 0.0, 0.0]);

        let mut h = FrameHistory::new(1, Startup::RepeatFirst);
        assert!(h.push(&pose, &[1.0, 0.0, 0.0]).unwrap());
        set.compute(&h, &[], &mut out).unwrap();
        assert_eq!(out, [0.0, 0.0, 0.0]);
        assert_eq!(h.transl(2), [1.0, 0.0, 0.0]);
        assert!(h.push(&pose, &[3.0, 0.0, 0.0]).unwrap());
        set.compute(&h, &[], &mut out).unwrap();
        assert_eq!(out, [2.0, 0.0, 0.0]);

        h.reset();
        assert_eq!(h.frames_pushed(), 0);
        assert!(set.compute(&h, &[], &mut out).is_err());
        assert!(h.push(&pose, &[7.0, 0.0, 0.0]).unwrap());
        set.compute(&h, &[], &mut out).unwrap();
        assert_eq!(out, [0.0, 0.0, 0.0]);
    }

    #[test]
    fn bad_frames_leave_the_history_untouched() {
        let mut h = FrameHistory::new(2, Startup::Research);
        h.push(&[0.1; 6], &[0.0; 3]).unwrap();
        let before = h.clone();
        assert!(h.push(&[0.1; 5], &[0.0; 3]).is_err());
        assert!(h.push(&[0.1, 0.1, f32::NAN, 0.1, 0.1, 0.1], &[0.0; 3]).is_err());
        assert!(h.push(&[0.1; 6], &[0.0, f32::INFINITY, 0.0]).is_err());
        assert_eq!(h, before);
        let saved = (h.frames_pushed(), h.values().to_vec());
        let mut other = FrameHistory::new(2, Startup::Research);
        other.restore(saved.0, &saved.1).unwrap();
        assert_eq!(other, h);
        assert!(other.restore(1, &saved.1[1..]).is_err());
    }

    #[test]
    fn block_validation_names_the_problem() {
        let e = FeatureSet::new(vec![FeatureBlock::PoseAxisAngle { joints: vec![0, 24] }], 24)
            .unwrap_err()
            .to_string();
        assert!(e.contains("block 0") && e.contains("joint 24"), "{e}");
        let e = FeatureSet::new(
            vec![
                FeatureBlock::Betas { count: 10 },
                FeatureBlock::ResearchAngularVelocity { joints: 30, dt: DT },
            ],
            24,
        )
        .unwrap_err()
        .to_string();
        assert!(e.contains("block 1") && e.contains("research_angular_velocity"), "{e}");
        assert!(FeatureSet::new(vec![FeatureBlock::RootVelocity { dt: 0.0 }], 24).is_err());
        assert_eq!(FeatureSet::research(24).unwrap().width(), 204);
    }

    #[test]
    fn pose_feature_and_betas() {
        let set =
            FeatureSet::new(vec![FeatureBlock::PoseFeature, FeatureBlock::Betas { count: 3 }], 2)
                .unwrap();
        assert_eq!(set.width(), 12);
        let mut h = FrameHistory::new(2, Startup::RepeatFirst);
        // Joint 1 rotated by 90 degrees about z.
        let half_pi = std::f32::consts::FRAC_PI_2;
        h.push(&[0.5, 0.5, 0.5, 0.0, 0.0, half_pi], &[0.0; 3]).unwrap();
        let mut out = [0.0f32; 12];
        set.compute(&h, &[0.7, -0.2], &mut out).unwrap();
        let expected = [-1.0, -1.0, 0.0, 1.0, -1.0, 0.0, 0.0, 0.0, 0.0];
        for (a, b) in out[..9].iter().zip(expected) {
            assert!((a - b).abs() < 1e-6, "{out:?}");
        }
        assert_eq!(&out[9..], &[0.7, -0.2, 0.0]);
    }
}
