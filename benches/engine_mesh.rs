//! Engine-mesh outputs of a posed demo character (6890 vertices; a remap of 6890 + 689 engine
//! vertices, the model's reversed plus a copy of every 10th vertex), against the plain copy of the vertices:
//!
//! - `engine_mesh/copy_vertices`: `copy_from_slice` of `Character::vertices` (the plain getter).
//! - `engine_mesh/remap_vertices`: `VertexRemap::vertices` (a gather into engine order).
//! - `engine_mesh/buffer_{f32,f16}_positions_{smpl,unreal}`: `write_vertex_buffer`, positions
//!   only, stride 32, with the remap.
//! - `engine_mesh/writer_f32_positions_normals_unreal`: `EngineMeshWriter::write` with normals
//!   (the normals are recomputed on every call: `Character::write_normals` from a `&Character`).
//!
//! Run: `cargo bench --bench engine_mesh`.

mod common;

use common::{walk_cycle, CYCLE};
use criterion::{black_box, criterion_group, criterion_main, Criterion};
use dsnet::character::Character;
use dsnet::engine_mesh::{
    write_vertex_buffer, Attribute, EngineMeshWriter, OutputFrame, ScalarFormat, VertexLayout,
    VertexRemap,
};
use dsnet::model::Model;
use std::sync::Arc;
use std::time::Duration;

fn config() -> Criterion {
    Criterion::default()
        .warm_up_time(Duration::from_millis(500))
        .measurement_time(Duration::from_secs(2))
        .sample_size(30)
}

fn engine_mesh(c: &mut Criterion) {
    let model = Arc::new(Model::demo());
    let v = model.num_vertices();
    let mut ch = Character::new(Arc::clone(&model), &[0.5]).unwrap();
    let poses = walk_cycle(24);
    ch.step(&poses[7 % CYCLE], &[0.0, 0.0, 0.3]).unwrap();
    let indices: Vec<u32> = (0..v as u32).rev().chain((0..v as u32).step_by(10)).collect();
    let remap = Arc::new(VertexRemap::new(&model, &indices).unwrap());
    let e = remap.len();
    let mut g = c.benchmark_group("engine_mesh");
    let mut out = vec![0.0f32; 3 * e];
    g.bench_function("copy_vertices", |b| {
        b.iter(|| out[..3 * v].copy_from_slice(black_box(ch.vertices())))
    });
    g.bench_function("remap_vertices", |b| {
        b.iter(|| remap.vertices(black_box(&ch), &mut out).unwrap())
    });
    let mut buf = vec![0u8; 32 * e];
    for (label, format) in [("f32", ScalarFormat::F32), ("f16", ScalarFormat::F16)] {
        for frame in [OutputFrame::Smpl, OutputFrame::Unreal] {
            let layout = VertexLayout {
                stride: 32,
                position: Some(Attribute { offset: 0, format }),
                normal: None,
                frame,
            };
            g.bench_function(format!("buffer_{label}_positions_{}", frame.name()), |b| {
                b.iter(|| {
                    write_vertex_buffer(
                        &layout,
                        Some(&remap),
                        black_box(ch.vertices()),
                        None,
                        &mut buf,
                    )
                    .unwrap()
                })
            });
        }
    }
    let layout = VertexLayout {
        stride: 32,
        position: Some(Attribute { offset: 0, format: ScalarFormat::F32 }),
        normal: Some(Attribute { offset: 12, format: ScalarFormat::F32 }),
        frame: OutputFrame::Unreal,
    };
    let mut writer = EngineMeshWriter::new(v, layout, Some(Arc::clone(&remap))).unwrap();
    g.bench_function("writer_f32_positions_normals_unreal", |b| {
        b.iter(|| writer.write(black_box(&ch), &mut buf).unwrap())
    });
    g.finish();
}

criterion_group! { name = benches; config = config(); targets = engine_mesh }
criterion_main!(benches);
