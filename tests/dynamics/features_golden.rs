//! The research code's 204 features, streamed one frame at a time through a `FrameHistory`, against
//! the research code's own output (`research_small.cases.safetensors`, computed by its
//! `generate_data.py` in float32).
//!
//! Tolerance: 1e-5 of each block's largest magnitude. The reference computed in float32, so its
//! accelerations (differences of velocities, divided by dt) carry about 3e-6 of that scale in
//! rounding; the runtime computes in f64.

use crate::dyn_support;

use dsnet::features::{FeatureSet, FrameHistory, Startup};
use dyn_support::Fixture;

#[test]
fn research_features_match_the_research_code() {
    let cases = Fixture::open("research_small.cases.safetensors");
    let poses = cases.f32("poses", &[40, 72]);
    let transl = cases.f32("transl", &[40, 3]);
    let expected = cases.f64("features", &[38, 204]);

    let set = FeatureSet::research(24).unwrap();
    assert_eq!(set.width(), 204);
    let mut history = FrameHistory::new(24, Startup::Research);
    let mut out = vec![0.0f32; 204];
    let blocks = [
        ("angular velocity", 0..66),
        ("root terms", 66..72),
        ("angular acceleration", 72..138),
        ("pose", 138..204),
    ];
    let mut worst = [0.0f64; 4];
    let scale: Vec<f64> = blocks
        .iter()
        .map(|(_, r)| {
            (0..38)
                .flat_map(|f| expected[f * 204 + r.start..f * 204 + r.end].iter())
                .fold(0.0f64, |m, v| m.max(v.abs()))
        })
        .collect();
    for n in 0..40 {
        let complete =
            history.push(&poses[n * 72..(n + 1) * 72], &transl[n * 3..(n + 1) * 3]).unwrap();
        assert_eq!(complete, n >= 2, "frame {n}");
        if n < 2 {
            assert!(set.compute(&history, &[], &mut out).is_err());
            continue;
        }
        set.compute(&history, &[], &mut out).unwrap();
        let row = &expected[(n - 2) * 204..(n - 1) * 204];
        for (b, (name, r)) in blocks.iter().enumerate() {
            for i in r.clone() {
                let rel = (out[i] as f64 - row[i]).abs() / scale[b];
                assert!(
                    rel <= 1e-5,
                    "frame {n} {name} value {i}: {} vs {} (rel {rel:e})",
                    out[i],
                    row[i]
                );
                worst[b] = worst[b].max(rel);
            }
        }
    }
    for (b, (name, _)) in blocks.iter().enumerate() {
        println!(
            "{name}: max error {:.3e} of the block's largest magnitude {:.4}",
            worst[b], scale[b]
        );
    }
}
