//! The engine-mesh calls allocate nothing per frame once their objects exist: the remapped
//! getters, the engine vertex buffer writer (Rust `EngineMeshWriter`, its normals' scratch made
//! once; C `dsnet_character_write_vertex_buffer`, normals cached in the character) and the frame
//! helpers, over steps that invalidate the normals each frame.

use crate::alloc_support;

use dsnet::capi::character::dsnet_character;
use dsnet::capi::dsnet_status;
use dsnet::capi::engine_mesh::*;
use dsnet::character::Character;
use dsnet::engine_mesh::{
    root_from_engine, Attribute, EngineMeshWriter, OutputFrame, ScalarFormat, VertexLayout,
    VertexRemap,
};
use dsnet::model::Model;
use std::sync::Arc;

pub fn engine_mesh_writes_allocate_nothing() {
    let model = Arc::new(Model::demo());
    let v = model.num_vertices();
    let indices: Vec<u32> = (0..v as u32).rev().chain(0..100).collect();
    let remap = Arc::new(VertexRemap::new(&model, &indices).unwrap());
    let e = remap.len();
    let layout = VertexLayout {
        stride: 32,
        position: Some(Attribute { offset: 0, format: ScalarFormat::F32 }),
        normal: Some(Attribute { offset: 13, format: ScalarFormat::F16 }),
        frame: OutputFrame::Unreal,
    };
    let mut writer = EngineMeshWriter::new(v, layout, Some(Arc::clone(&remap))).unwrap();
    let mut buf = vec![0u8; writer.buffer_size()];
    let mut out = vec![0.0f32; 3 * e];
    let mut transforms = vec![0.0f32; 16 * model.num_joints()];
    let c_layout = dsnet_vertex_layout {
        stride: 32,
        normal_offset: 13,
        normal_format: dsnet_vertex_format::F16 as i32,
        frame: dsnet_output_frame::Unity as i32,
        ..dsnet_vertex_layout_default()
    };
    let mut c_remap = std::ptr::null_mut();
    let mut c_model = std::ptr::null_mut();
    // SAFETY: the demo body (NULL path, default params), then a live model handle, indices with
    // their length and valid out-pointers.
    unsafe {
        assert_eq!(
            dsnet::capi::model::dsnet_model_load(std::ptr::null(), std::ptr::null(), &mut c_model),
            dsnet_status::Ok
        );
        assert_eq!(
            dsnet_vertex_remap_new(c_model, indices.as_ptr(), e, &mut c_remap),
            dsnet_status::Ok
        );
    }
    let mut c_ch: *mut dsnet_character = std::ptr::null_mut();
    // SAFETY: a live model and a valid out-pointer.
    unsafe {
        assert_eq!(
            dsnet::capi::character::dsnet_character_new(c_model, std::ptr::null(), 0, &mut c_ch),
            dsnet_status::Ok
        );
    }
    let mut ch = Character::new(Arc::clone(&model), &[0.3]).unwrap();
    let poses: Vec<Vec<f32>> = (0..4)
        .map(|t| (0..72).map(|i| 0.2 * ((t * 72 + i) as f32 * 0.37).sin()).collect())
        .collect();
    let rotation = [1.0f32, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0];
    let n = alloc_support::on_this_thread(|| {
        for (t, pose) in poses.iter().enumerate() {
            ch.step(pose, &[0.0, 0.01 * t as f32, 0.0]).unwrap();
            writer.write(&ch, &mut buf).unwrap();
            remap.vertices(&ch, &mut out).unwrap();
            remap.normals(&mut ch, &mut out).unwrap();
            OutputFrame::Unity
                .convert_transforms(ch.skinning_transforms(), &mut transforms)
                .unwrap();
            root_from_engine(OutputFrame::Unreal, &rotation, [1.0, 2.0, 90.0], [0.0; 3]).unwrap();
            // SAFETY: live handles made above, buffers with their lengths.
            unsafe {
                let s = dsnet::capi::character::dsnet_character_step(
                    c_ch,
                    pose.as_ptr(),
                    72,
                    [0.0f32; 3].as_ptr(),
                    std::ptr::null_mut(),
                    0,
                );
                assert_eq!(s, dsnet_status::Ok);
                let s = dsnet_character_write_vertex_buffer(
                    c_ch,
                    &c_layout,
                    c_remap,
                    buf.as_mut_ptr(),
                    buf.len(),
                );
                assert_eq!(s, dsnet_status::Ok);
                let s = dsnet_character_get_normals_remapped(
                    c_ch,
                    c_remap,
                    out.as_mut_ptr(),
                    out.len(),
                );
                assert_eq!(s, dsnet_status::Ok);
                let s = dsnet_output_frame_convert_points(
                    2,
                    ch.vertices().as_ptr(),
                    3 * v,
                    out.as_mut_ptr(),
                    out.len(),
                );
                assert_eq!(s, dsnet_status::Ok);
            }
        }
    });
    assert_eq!(n, 0, "allocations during per-frame engine-mesh work");
    // SAFETY: handles made above, freed once.
    unsafe {
        dsnet_vertex_remap_free(c_remap);
        dsnet::capi::character::dsnet_character_free(c_ch);
        dsnet::capi::model::dsnet_model_free(c_model);
    }
}
