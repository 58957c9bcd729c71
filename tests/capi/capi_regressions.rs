//! Regression cases found by the fuzz targets (fuzz/README.md), replayed through the C API on
//! stable so that they stay fixed.

use crate::capi_support;

use capi_support::{last_error, BatchHandle, CharacterHandle, ModelHandle};
use std::ptr::null_mut;

use dsnet::capi::batch::*;
use dsnet::capi::character::*;
use dsnet::capi::dsnet_status;
use dsnet::capi::model::*;
use dsnet::capi::playback::*;

/// capi_sequence crash-432f741f (2026-12-16): `dsnet_batch_advance` with a valid but huge
/// `dt` (1e300 s) saturated the planned model-frame count to `u64::MAX`, and counting the
/// frames (`last + 1`) overflowed: a panic (debug assertions) that poisoned the batch, or (release)
/// zero frames where a single advance runs `max_steps_per_advance`. Now the batch gives the
/// single advances' results (to f32 rounding, as docs/C_API.md says of batches) and frame
/// counts, for 1e300 and other huge steps.
#[test]
fn batch_advance_with_a_huge_dt_equals_single_advances() {
    let mut m = null_mut();
    // SAFETY: a NUL-terminated name, default params, a valid out pointer.
    let s = unsafe { dsnet_model_load_demo(c"demo".as_ptr(), std::ptr::null(), &mut m) };
    assert_eq!(s, dsnet_status::Ok, "{}", last_error());
    let model = ModelHandle(m);
    // SAFETY: a live model.
    let (j, v) = unsafe { (dsnet_model_num_joints(model.0), dsnet_model_num_vertices(model.0)) };
    let new = || {
        let mut c = null_mut();
        // SAFETY: a live model, no betas, a valid out pointer.
        assert_eq!(
            unsafe { dsnet_character_new(model.0, std::ptr::null(), 0, &mut c) },
            dsnet_status::Ok
        );
        CharacterHandle(c)
    };
    let (a, b) = (new(), new());
    let mut bh = null_mut();
    // SAFETY: a live model, a valid out pointer.
    assert_eq!(unsafe { dsnet_batch_new(model.0, 1, &mut bh) }, dsnet_status::Ok);
    let batch = BatchHandle(bh);
    let transl = [0.0f32, 0.9, 0.0];
    for (f, dt) in [1.0 / 60.0, 1e300, f64::MAX, 1e20, 1.0 / 60.0].into_iter().enumerate() {
        let pose: Vec<f32> = (0..3 * j).map(|i| 0.01 * ((i + 3 * f) % 13) as f32).collect();
        // SAFETY: live handles; arrays of the lengths passed.
        let s = unsafe {
            dsnet_character_advance(
                a.0,
                pose.as_ptr(),
                pose.len(),
                transl.as_ptr(),
                dt,
                null_mut(),
                0,
            )
        };
        assert_eq!(s, dsnet_status::Ok, "single, dt {dt}: {}", last_error());
        let chars = [b.0];
        let mut statuses = [dsnet_status::Ok];
        // SAFETY: as above.
        let s = unsafe {
            dsnet_batch_advance(
                batch.0,
                chars.as_ptr(),
                1,
                pose.as_ptr(),
                pose.len(),
                transl.as_ptr(),
                3,
                dt,
                statuses.as_mut_ptr(),
                1,
                null_mut(),
                0,
                null_mut(),
            )
        };
        assert_eq!(s, dsnet_status::Ok, "batch, dt {dt}: {}", last_error());
        let (mut va, mut vb) = (vec![0f32; 3 * v], vec![0f32; 3 * v]);
        // SAFETY: live characters; buffers of the lengths passed.
        unsafe {
            assert_eq!(
                dsnet_character_get_vertices(a.0, va.as_mut_ptr(), va.len()),
                dsnet_status::Ok
            );
            assert_eq!(
                dsnet_character_get_vertices(b.0, vb.as_mut_ptr(), vb.len()),
                dsnet_status::Ok
            );
            assert_eq!(
                dsnet_character_frame_index(a.0),
                dsnet_character_frame_index(b.0),
                "dt {dt}"
            );
        }
        assert!(va.iter().all(|x| x.is_finite()), "dt {dt}");
        let differ = va.iter().zip(&vb).filter(|(x, y)| x.to_bits() != y.to_bits()).count();
        assert!(va.iter().zip(&vb).all(|(x, y)| (x - y).abs() <= 1e-5), "dt {dt}: {differ} differ");
    }
}
