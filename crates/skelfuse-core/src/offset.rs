//! The output offset of a fusion model: a fixed fusion of the network's own input that its output
//! is added to.
//!
//! A *direct* model (the paper's, [`OutputOffset::None`]) outputs the fused normalised skeleton. A
//! *residual* model ([`OutputOffset::ViewsLevelMean`]) outputs a correction to, per joint, the mean
//! of the views' normalised positions weighted by their confidence level — read from the input
//! itself (the [`crate::features`] layout), so it costs a pass over K·J values and nothing else:
//!
//! `output[3j + a] = network(input)[3j + a] + Σ_k w[c_kj] · x_kja / Σ_k w[c_kj]`, and `+ 0` for a
//! joint no view reports (Σ w = 0), where `x_kj` and `c_kj` are the input's `[x, y, z]` and `c` of
//! camera k, joint j.
//!
//! Why: a network that outputs the skeleton outright learns a pose prior as much as a fusion rule
//! and is far off on motions it was not trained on; a network that corrects a fusion of the views
//! starts from that fusion and stays near it where its training says nothing (docs/learning.md).

use crate::features::VALUES_PER_JOINT;

/// Name of a direct model's offset in the model file's `output_offset` metadata.
pub const NONE: &str = "none";
/// Name of the confidence-level mean of the views.
pub const VIEWS_LEVEL_MEAN: &str = "views_level_mean_v1";

/// What a model's network output is added to.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum OutputOffset {
    /// Nothing: the network outputs the skeleton (the paper's network).
    None,
    /// The per-joint mean of the views weighted by `level_weights[c]` for confidence level c
    /// (NONE, LOW, MEDIUM, HIGH); `level_weights[0]` is 0.
    ViewsLevelMean {
        /// Weight per confidence level, all finite and ≥ 0, NONE's 0, some > 0.
        level_weights: [f32; 4],
    },
}

impl OutputOffset {
    /// The name stored in the model file.
    pub fn name(&self) -> &'static str {
        match self {
            OutputOffset::None => NONE,
            OutputOffset::ViewsLevelMean { .. } => VIEWS_LEVEL_MEAN,
        }
    }

    /// Why these level weights cannot be used, if they cannot.
    pub fn check_level_weights(level_weights: &[f32]) -> Result<[f32; 4], String> {
        let w: [f32; 4] = level_weights.try_into().map_err(|_| format!("4 weights (NONE, LOW, MEDIUM, HIGH), got {}", level_weights.len()))?;
        if w.iter().any(|v| !v.is_finite() || *v < 0.0) || w[0] != 0.0 || w.iter().all(|v| *v == 0.0) {
            return Err(format!("finite weights >= 0 with NONE's 0 and some > 0, got {w:?}"));
        }
        Ok(w)
    }

    /// Add the offset of each of `frames` inputs (`input` `[frames * K*J*4]`) to its output
    /// (`output` `[frames * J*3]`); `joints` is J.
    pub fn add_to(&self, input: &[f32], frames: usize, joints: usize, output: &mut [f32]) {
        let OutputOffset::ViewsLevelMean { level_weights } = self else { return };
        if frames == 0 || joints == 0 {
            return;
        }
        let (frame_in, frame_out) = (input.len() / frames, joints * 3);
        let cameras = frame_in / (joints * VALUES_PER_JOINT);
        for (x, out) in input.chunks_exact(frame_in).zip(output.chunks_exact_mut(frame_out)) {
            for (j, o) in out.chunks_exact_mut(3).enumerate() {
                let (mut sum, mut weight) = ([0.0f32; 3], 0.0f32);
                for k in 0..cameras {
                    let v = &x[VALUES_PER_JOINT * (k * joints + j)..][..VALUES_PER_JOINT];
                    // The layout writes c as 0..=3; anything else (never written) counts as NONE.
                    let w = if (0.0..=3.0).contains(&v[3]) { level_weights[v[3] as usize] } else { 0.0 };
                    for (s, value) in sum.iter_mut().zip(&v[..3]) {
                        *s += w * value;
                    }
                    weight += w;
                }
                if weight > 0.0 {
                    for (o, s) in o.iter_mut().zip(sum) {
                        *o += s / weight;
                    }
                }
            }
        }
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]
mod tests {
    use super::*;

    #[test]
    fn weighted_mean_of_the_views_per_joint() {
        // K = 2, J = 2: joint 0 seen MEDIUM by both, joint 1 LOW by camera 0 and NONE by camera 1.
        let input = [
            10.0, 0.0, 0.0, 2.0, /* */ 5.0, 5.0, 5.0, 1.0, // camera 0
            30.0, 0.0, 6.0, 2.0, /* */ 0.0, 0.0, 0.0, 0.0, // camera 1
        ];
        let offset = OutputOffset::ViewsLevelMean { level_weights: [0.0, 0.5, 1.0, 1.0] };
        let mut out = [1.0; 6];
        offset.add_to(&input, 1, 2, &mut out);
        assert_eq!(out, [21.0, 1.0, 4.0, 6.0, 6.0, 6.0]);
        // Nothing seen: nothing added; a direct model adds nothing at all.
        let mut out = [1.0; 6];
        offset.add_to(&[0.0; 16], 1, 2, &mut out);
        assert_eq!(out, [1.0; 6]);
        OutputOffset::None.add_to(&input, 1, 2, &mut out);
        assert_eq!(out, [1.0; 6]);
    }

    #[test]
    fn frames_are_independent() {
        let one = [1.0, 2.0, 3.0, 2.0, 7.0, 8.0, 9.0, 3.0];
        let two: Vec<f32> = one.iter().chain(&[0.0; 8]).copied().collect();
        let offset = OutputOffset::ViewsLevelMean { level_weights: [0.0, 0.05, 1.0, 1.0] };
        let mut out = vec![0.0; 6];
        offset.add_to(&two, 2, 1, &mut out);
        assert_eq!(&out[..3], &[4.0, 5.0, 6.0]);
        assert_eq!(&out[3..], &[0.0; 3]);
    }

    #[test]
    fn level_weights_are_checked() {
        assert!(OutputOffset::check_level_weights(&[0.0, 0.05, 1.0, 1.0]).is_ok());
        for bad in [&[0.0, 1.0, 1.0][..], &[0.1, 1.0, 1.0, 1.0], &[0.0; 4], &[0.0, -1.0, 1.0, 1.0], &[0.0, f32::NAN, 1.0, 1.0]] {
            assert!(OutputOffset::check_level_weights(bad).is_err(), "{bad:?}");
        }
    }
}
