//! Tests on the demo body: a synthetic seam split, vertex buffers against the plain outputs, the
//! output frames against the body's own axes, transforms, winding and the root helpers.

use super::*;
use crate::body::normals::vertex_normals;
use crate::body::SMPL_JOINT_NAMES;
use crate::character::Character;
use crate::demo::dynamics::DemoLatent;
use crate::model::{Model, ModelParams};
use half::f16;
use std::sync::Arc;

fn pose(frame: usize) -> Vec<f32> {
    (0..72).map(|i| 0.3 * ((i as f32) * 0.37 + frame as f32 * 0.21).sin()).collect()
}

fn posed(model: &Arc<Model>) -> Character {
    let mut ch = Character::new(Arc::clone(model), &[0.5, -0.3]).unwrap();
    for f in 0..3 {
        ch.step(&pose(f), &[0.1 * f as f32, 0.02, 0.3 * f as f32]).unwrap();
    }
    ch
}

/// A seam split of a mesh along the plane x = 0 (the body's sagittal plane): faces whose centroid
/// has x > 0 keep their vertices, the others use a copy of each vertex both sides share. The
/// engine's vertices are the model's in a shuffled order, then the copies. Returns the remap
/// indices, the engine faces and which engine vertices lie on the seam.
fn seam_split(positions: &[f32], faces: &[[u32; 3]]) -> (Vec<u32>, Vec<[u32; 3]>, Vec<bool>) {
    let v = positions.len() / 3;
    let left = |f: &[u32; 3]| f.iter().map(|&i| positions[3 * i as usize]).sum::<f32>() > 0.0;
    let (mut on_left, mut on_right) = (vec![false; v], vec![false; v]);
    for f in faces {
        let side = if left(f) { &mut on_left } else { &mut on_right };
        f.iter().for_each(|&i| side[i as usize] = true);
    }
    // A fixed shuffle: a multiplicative permutation of 0..v (7919 is prime, v = 6890 is not a
    // multiple of it).
    let order: Vec<u32> = (0..v).map(|k| ((k * 7919 + 13) % v) as u32).collect();
    let mut first = vec![0u32; v];
    for (e, &m) in order.iter().enumerate() {
        first[m as usize] = e as u32;
    }
    let mut remap = order.clone();
    let mut copy = vec![u32::MAX; v];
    for m in 0..v {
        if on_left[m] && on_right[m] {
            copy[m] = remap.len() as u32;
            remap.push(m as u32);
        }
    }
    let engine_faces = faces
        .iter()
        .map(|f| {
            let l = left(f);
            f.map(|m| {
                if !l && copy[m as usize] != u32::MAX {
                    copy[m as usize]
                } else {
                    first[m as usize]
                }
            })
        })
        .collect();
    let seam = remap.iter().map(|&m| copy[m as usize] != u32::MAX).collect();
    (remap, engine_faces, seam)
}

#[test]
fn a_seam_split_of_the_demo_body_gets_the_model_outputs_in_engine_order() {
    let model =
        Arc::new(Model::demo_with_dynamics(DemoLatent::Z8, &ModelParams::default()).unwrap());
    let mut ch = posed(&model);
    let (v, faces) = (model.num_vertices(), model.faces());
    let (indices, engine_faces, seam) = seam_split(ch.shaped_template(), faces);
    let e = indices.len();
    let seam_vertices = seam.iter().filter(|&&s| s).count();
    assert!(
        e > v && seam_vertices > 50,
        "the cut crosses the body: {e} engine vertices, {v} model"
    );
    let remap = VertexRemap::new(&model, &indices).unwrap();
    assert_eq!((remap.len(), remap.num_model_vertices()), (e, v));

    let mut verts = vec![0.0; 3 * e];
    remap.vertices(&ch, &mut verts).unwrap();
    // The engine mesh is the model mesh: every engine triangle has its model triangle's corners.
    for (ef, mf) in engine_faces.iter().zip(faces) {
        for k in 0..3 {
            let (a, b) = (3 * ef[k] as usize, 3 * mf[k] as usize);
            assert_eq!(verts[a..a + 3], ch.vertices()[b..b + 3]);
        }
    }
    let mut offsets = vec![0.0; 3 * e];
    remap.dynamic_offsets(&ch, &mut offsets).unwrap();
    assert!(offsets.iter().any(|&x| x != 0.0), "the demo dynamics give offsets");
    for (k, &m) in indices.iter().enumerate() {
        let m = 3 * m as usize;
        assert_eq!(offsets[3 * k..3 * k + 3], ch.dynamic_offsets()[m..m + 3]);
    }

    // Normals: the model's, smooth across the seam. The split mesh's own normals equal them
    // off the seam (same faces, same order) and show the crease on it.
    let mut normals = vec![0.0; 3 * e];
    remap.normals(&mut ch, &mut normals).unwrap();
    let mut split = vec![0.0; 3 * e];
    vertex_normals(&verts, &engine_faces, &mut split);
    let (mut creased, mut worst) = (0, 1.0f32);
    for k in 0..e {
        let (n, s) = (&normals[3 * k..3 * k + 3], &split[3 * k..3 * k + 3]);
        let m = 3 * indices[k] as usize;
        assert_eq!(n, &ch.normals()[m..m + 3]);
        if seam[k] {
            let dot: f32 = (0..3).map(|i| n[i] * s[i]).sum();
            creased += usize::from(dot < 0.9999);
            worst = worst.min(dot);
        } else {
            assert_eq!(n, s, "engine vertex {k} off the seam");
        }
    }
    assert!(
        2 * creased > seam_vertices && worst < 0.99,
        "the split mesh's normals crease at the seam: {creased} of {seam_vertices}, worst cos {worst}"
    );

    // The vertex buffer with the remap: the same values.
    let layout = VertexLayout {
        stride: 24,
        position: Some(Attribute { offset: 0, format: ScalarFormat::F32 }),
        normal: Some(Attribute { offset: 12, format: ScalarFormat::F32 }),
        frame: OutputFrame::Smpl,
    };
    let mut writer = EngineMeshWriter::new(v, layout, Some(Arc::new(remap.clone()))).unwrap();
    let mut buf = vec![0u8; writer.buffer_size()];
    writer.write(&ch, &mut buf).unwrap();
    let floats: Vec<f32> =
        buf.chunks_exact(4).map(|b| f32::from_ne_bytes(b.try_into().unwrap())).collect();
    for k in 0..e {
        assert_eq!(floats[6 * k..6 * k + 3], verts[3 * k..3 * k + 3]);
        assert_eq!(floats[6 * k + 3..6 * k + 6], normals[3 * k..3 * k + 3]);
    }
}

#[test]
fn remap_indices_are_validated() {
    let model = Model::demo();
    let e = VertexRemap::new(&model, &[]).unwrap_err().to_string();
    assert!(e.contains("vertex remap indices: empty"), "{e}");
    let e = VertexRemap::new(&model, &[0, 5, 6890, 1]).unwrap_err().to_string();
    assert!(e.contains("engine vertex 2 maps to model vertex 6890, out of range 0..6890"), "{e}");
    let r = VertexRemap::for_vertices(10, &[3, 9]).unwrap();
    let mut out = [0.0; 6];
    let e = r.gather(&[0.0; 3 * 6890], &mut out).unwrap_err().to_string();
    assert!(e.contains("expected 30 values, got 20670"), "{e}");
    let ch = Character::new(Arc::new(model), &[]).unwrap();
    let e = r.vertices(&ch, &mut out).unwrap_err().to_string();
    assert!(e.contains("made for a model of 10 vertices, used with one of 6890"), "{e}");
    let e =
        VertexRemap::new(ch.model(), &[1, 2]).unwrap().vertices(&ch, &mut out[..5]).unwrap_err();
    assert!(e.to_string().contains("buffer holds 5 values, 6 needed"), "{e}");
}

fn read3(bytes: &[u8], format: ScalarFormat) -> [f32; 3] {
    match format {
        ScalarFormat::F32 => {
            [0, 1, 2].map(|k| f32::from_ne_bytes(bytes[4 * k..4 * k + 4].try_into().unwrap()))
        }
        ScalarFormat::F16 => [0, 1, 2]
            .map(|k| f16::from_ne_bytes(bytes[2 * k..2 * k + 2].try_into().unwrap()).to_f32()),
    }
}

#[test]
fn vertex_buffers_match_the_plain_outputs_in_every_frame_and_format() {
    let model = Arc::new(Model::demo());
    let mut ch = posed(&model);
    let v = model.num_vertices();
    let normals = ch.normals().to_vec();
    for frame in OutputFrame::ALL {
        let mut p = vec![0.0; 3 * v];
        let mut n = vec![0.0; 3 * v];
        frame.convert_points(ch.vertices(), &mut p).unwrap();
        frame.convert_directions(&normals, &mut n).unwrap();
        for (pf, nf) in [
            (ScalarFormat::F32, ScalarFormat::F32),
            (ScalarFormat::F16, ScalarFormat::F16),
            (ScalarFormat::F32, ScalarFormat::F16),
        ] {
            // Unaligned offsets: position at byte 3, normal at 17, a uv after it the writer
            // must leave alone.
            let layout = VertexLayout {
                stride: 37,
                position: Some(Attribute { offset: 3, format: pf }),
                normal: Some(Attribute { offset: 17, format: nf }),
                frame,
            };
            let mut writer = EngineMeshWriter::new(v, layout, None).unwrap();
            let mut buf = vec![0xABu8; writer.buffer_size() + 5];
            writer.write(&ch, &mut buf).unwrap();
            for k in 0..v {
                let vert = &buf[37 * k..37 * (k + 1)];
                let round =
                    |x: f32, f| if f == ScalarFormat::F16 { f16::from_f32(x).to_f32() } else { x };
                let want_p = [0, 1, 2].map(|i| round(p[3 * k + i], pf));
                let want_n = [0, 1, 2].map(|i| round(n[3 * k + i], nf));
                assert_eq!(read3(&vert[3..], pf), want_p, "{frame:?} vertex {k}");
                assert_eq!(read3(&vert[17..], nf), want_n, "{frame:?} normal {k}");
                assert!(vert[..3].iter().all(|&b| b == 0xAB));
                let end = 17 + nf.vec3_size();
                assert!(vert[3 + pf.vec3_size()..17]
                    .iter()
                    .chain(&vert[end..])
                    .all(|&b| b == 0xAB));
            }
            assert!(buf[37 * v..].iter().all(|&b| b == 0xAB), "past the last vertex");
        }
    }
    // Positions only, f32 SMPL, stride 12: the plain vertices' bytes.
    let mut buf = vec![0u8; 12 * v];
    write_vertex_buffer(&VertexLayout::default(), None, ch.vertices(), None, &mut buf).unwrap();
    let plain: Vec<u8> = ch.vertices().iter().flat_map(|x| x.to_ne_bytes()).collect();
    assert_eq!(buf, plain);
}

#[test]
fn bad_layouts_and_buffers_are_refused_naming_the_field() {
    let model = Arc::new(Model::demo());
    let ch = posed(&model);
    let v = model.num_vertices();
    let pos = |offset| Some(Attribute { offset, format: ScalarFormat::F32 });
    let half = |offset| Some(Attribute { offset, format: ScalarFormat::F16 });
    let base =
        VertexLayout { stride: 24, position: pos(0), normal: pos(12), frame: OutputFrame::Smpl };
    for (layout, needle) in [
        (VertexLayout { stride: 0, ..base }, "layout.stride is 0"),
        (
            VertexLayout { stride: 20, ..base },
            "layout.normal_offset is 12: its 3 f32 values (12 bytes) end past layout.stride 20",
        ),
        (VertexLayout { position: pos(13), normal: None, ..base }, "layout.position_offset is 13"),
        (
            VertexLayout { normal: half(10), ..base },
            "layout.normal_offset 10 overlaps the position",
        ),
        (VertexLayout { position: None, normal: None, ..base }, "neither position nor normal"),
        (VertexLayout { stride: MAX_STRIDE + 1, ..base }, "layout.stride is 65537"),
    ] {
        let e = EngineMeshWriter::new(v, layout, None).unwrap_err().to_string();
        assert!(e.contains(needle), "{e} lacks {needle}");
    }
    let mut writer = EngineMeshWriter::new(v, base, None).unwrap();
    let mut buf = vec![7u8; 24 * v - 1];
    let e = writer.write(&ch, &mut buf).unwrap_err().to_string();
    assert!(e.contains(&format!("holds {} bytes, {} needed", 24 * v - 1, 24 * v)), "{e}");
    assert!(buf.iter().all(|&b| b == 7), "a failed write leaves the buffer alone");
    // f16 positions in centimetres beyond 655 m: an error, not infinity.
    let far = vec![700.0f32; 3 * v];
    let layout =
        VertexLayout { position: half(0), normal: None, frame: OutputFrame::Unreal, ..base };
    let mut buf = vec![0u8; 24 * v];
    let e = write_vertex_buffer(&layout, None, &far, None, &mut buf).unwrap_err().to_string();
    assert!(e.contains("beyond f16's range"), "{e}");
    assert!(buf.iter().all(|&b| b == 0));
    let e =
        write_vertex_buffer(&base, None, ch.vertices(), None, &mut buf).unwrap_err().to_string();
    assert!(e.contains("the layout has a normal, but no normals were given"), "{e}");
    let other =
        EngineMeshWriter::new(10, VertexLayout::default(), None).unwrap().write(&ch, &mut buf);
    assert!(other.unwrap_err().to_string().contains("made for a model of 10 vertices"));
}

/// The demo body's own axes, in each frame: up, forward (the feet point forward), the body's left.
#[test]
fn frames_match_the_engines_axes_on_the_demo_body() {
    let model = Arc::new(Model::demo());
    let mut ch = Character::new(Arc::clone(&model), &[]).unwrap();
    ch.step(&[0.0; 72], &[0.0; 3]).unwrap();
    let joint = |name: &str| {
        let j = SMPL_JOINT_NAMES.iter().position(|n| *n == name).unwrap();
        [ch.joints()[3 * j], ch.joints()[3 * j + 1], ch.joints()[3 * j + 2]]
    };
    let sub = |a: [f32; 3], b: [f32; 3]| [a[0] - b[0], a[1] - b[1], a[2] - b[2]];
    let up = sub(joint("head"), joint("pelvis"));
    let forward = sub(joint("left_foot"), joint("left_ankle"));
    let left = sub(joint("left_hip"), joint("right_hip"));
    // SMPL: y up, facing +z, the left side towards +x.
    assert!(up[1] > 0.3 && forward[2] > 0.05 && left[0] > 0.1, "{up:?} {forward:?} {left:?}");
    // The body's front is +z: the mean normal of the front-most vertices points +z.
    let d = |f: OutputFrame, x| f.direction(x);
    // Unity: y up, forward +z, right +x (so the left is -x); metres.
    let u = OutputFrame::Unity;
    assert!(d(u, up)[1] > 0.3 && d(u, forward)[2] > 0.05 && d(u, left)[0] < -0.1);
    // Unreal: z up, forward +X, right +Y (the left is -Y); centimetres.
    let r = OutputFrame::Unreal;
    assert!(d(r, up)[2] > 0.3 && d(r, forward)[0] > 0.05 && d(r, left)[1] < -0.1);
    let mut cm = vec![0.0; ch.vertices().len()];
    r.convert_points(ch.vertices(), &mut cm).unwrap();
    let z: Vec<f32> = cm.chunks_exact(3).map(|p| p[2]).collect();
    let height =
        z.iter().cloned().fold(f32::MIN, f32::max) - z.iter().cloned().fold(f32::MAX, f32::min);
    assert!((160.0..180.0).contains(&height), "{height} cm");
    // Round trips.
    for f in OutputFrame::ALL {
        let p = [0.25, -1.5, 3.0];
        assert_eq!(f.point_to_smpl(f.point(p)), p);
        assert_eq!(f.direction_to_smpl(f.direction(p)), p);
        assert_eq!(f.flips_handedness(), f != OutputFrame::Smpl);
    }
}

/// `T' = C T C^-1` maps converted rest joints to converted posed joints, as `T` does in SMPL; the
/// engine winding keeps the converted mesh's face normals pointing out, along its normals.
#[test]
fn transforms_and_winding_convert_with_the_frame() {
    let model = Arc::new(Model::demo());
    let mut ch = posed(&model);
    let (v, j) = (model.num_vertices(), model.num_joints());
    let normals = ch.normals().to_vec();
    let faces: Vec<u32> = model.faces().iter().flatten().copied().collect();
    for frame in OutputFrame::ALL {
        let mut t = vec![0.0; 16 * j];
        frame.convert_transforms(ch.skinning_transforms(), &mut t).unwrap();
        let s = frame.scale();
        for k in 0..j {
            let rest = frame.point([0, 1, 2].map(|i| ch.rest_joints()[3 * k + i]));
            let posed = frame.point([0, 1, 2].map(|i| ch.joints()[3 * k + i]));
            let m = &t[16 * k..16 * k + 16];
            for i in 0..3 {
                let got = m[4 * i] * rest[0]
                    + m[4 * i + 1] * rest[1]
                    + m[4 * i + 2] * rest[2]
                    + m[4 * i + 3];
                assert!(
                    (got - posed[i]).abs() < 2e-5 * s,
                    "{frame:?} joint {k}: {got} vs {}",
                    posed[i]
                );
            }
            assert_eq!(m[12..16], [0.0, 0.0, 0.0, 1.0]);
        }
        let mut p = vec![0.0; 3 * v];
        let mut n = vec![0.0; 3 * v];
        frame.convert_points(ch.vertices(), &mut p).unwrap();
        frame.convert_directions(&normals, &mut n).unwrap();
        let mut ef = vec![0u32; faces.len()];
        frame.engine_faces(&faces, &mut ef).unwrap();
        let tris: Vec<[u32; 3]> = ef.chunks_exact(3).map(|f| [f[0], f[1], f[2]]).collect();
        let mut recomputed = vec![0.0; 3 * v];
        vertex_normals(&p, &tris, &mut recomputed);
        let agree = (0..v)
            .filter(|&k| (0..3).map(|i| recomputed[3 * k + i] * n[3 * k + i]).sum::<f32>() > 0.999)
            .count();
        assert_eq!(agree, v, "{frame:?}: the engine winding's normals are the converted normals");
        // And the original winding in a mirrored frame is inside out.
        let orig: Vec<[u32; 3]> = model.faces().to_vec();
        vertex_normals(&p, &orig, &mut recomputed);
        let inward = (0..v)
            .filter(|&k| (0..3).map(|i| recomputed[3 * k + i] * n[3 * k + i]).sum::<f32>() < 0.0)
            .count();
        assert_eq!(inward == v, frame.flips_handedness(), "{frame:?}");
    }
    let e = OutputFrame::Unity.engine_faces(&[0, 1], &mut [0; 2]).unwrap_err();
    assert!(e.to_string().contains("not whole triangles"));
}

fn mat_from_aa(aa: [f32; 3]) -> [f64; 9] {
    crate::body::rotation::rodrigues(aa)
}

#[test]
fn root_transforms_round_trip_and_place_the_pelvis() {
    let model = Arc::new(Model::demo());
    let mut ch = Character::new(Arc::clone(&model), &[0.8]).unwrap();
    let rest_root = [ch.rest_joints()[0], ch.rest_joints()[1], ch.rest_joints()[2]];
    let cases: [([f32; 3], [f32; 3]); 4] = [
        ([0.0, 0.0, 0.0], [0.0, 0.0, 0.0]),
        ([0.3, -1.2, 0.5], [1.5, 0.1, -2.0]),
        ([0.0, 3.1, 0.0], [-4.0, 0.0, 7.0]),
        ([2.0, 1.0, -1.5], [0.2, 0.9, 0.3]),
    ];
    for frame in OutputFrame::ALL {
        for (aa, transl) in cases {
            let (r, p) = root_to_engine(frame, aa, transl, rest_root).unwrap();
            let back = root_from_engine(frame, &r, p, rest_root).unwrap();
            let (m0, m1) = (mat_from_aa(aa), mat_from_aa(back.axis_angle));
            let err = (0..9).map(|i| (m0[i] - m1[i]).abs()).fold(0.0, f64::max);
            assert!(err < 1e-5, "{frame:?} {aa:?}: rotation error {err}");
            for k in 0..3 {
                assert!((back.transl[k] - transl[k]).abs() < 1e-5, "{frame:?} {transl:?} {back:?}");
            }
            // Step with the SMPL root: the engine sees its pelvis where it asked, turned as asked.
            let mut pose = pose(1);
            pose[..3].copy_from_slice(&back.axis_angle);
            ch.step(&pose, &back.transl).unwrap();
            let pelvis = frame.point([ch.joints()[0], ch.joints()[1], ch.joints()[2]]);
            for k in 0..3 {
                assert!((pelvis[k] - p[k]).abs() < 1e-4 * frame.scale(), "{frame:?}");
            }
            let mut t = [0.0; 16];
            frame.convert_transforms(&ch.skinning_transforms()[..16], &mut t).unwrap();
            for (i, &x) in r.iter().enumerate() {
                assert!((t[4 * (i / 3) + i % 3] - x).abs() < 1e-5, "{frame:?} rotation");
            }
        }
    }
    // Quaternions: a 90 degree turn about the engine's up axis, as a matrix and as (x, y, z, w).
    let h = std::f32::consts::FRAC_1_SQRT_2;
    let (up_q, up_m): ([f32; 4], [f32; 9]) =
        ([0.0, 0.0, h, h], [0.0, -1.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0]);
    let a = root_from_engine_quaternion(OutputFrame::Unreal, up_q, [10.0, 20.0, 90.0], rest_root)
        .unwrap();
    let b = root_from_engine(OutputFrame::Unreal, &up_m, [10.0, 20.0, 90.0], rest_root).unwrap();
    for k in 0..3 {
        assert!((a.axis_angle[k] - b.axis_angle[k]).abs() < 1e-6 && a.transl[k] == b.transl[k]);
    }
    // About Unreal's up (+Z) is about SMPL's up (+y), with the opposite sign (mirrored frame).
    assert!(a.axis_angle[0].abs() < 1e-6 && a.axis_angle[2].abs() < 1e-6, "{a:?}");
    assert!((a.axis_angle[1] + std::f32::consts::FRAC_PI_2).abs() < 1e-6, "{a:?}");
    assert!(
        (a.transl[0] - (-0.2 - rest_root[0])).abs() < 1e-6
            && (a.transl[2] - (0.1 - rest_root[2])).abs() < 1e-6
    );
    let e = root_from_engine(
        OutputFrame::Unity,
        &[2.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0],
        [0.0; 3],
        rest_root,
    );
    assert!(e.unwrap_err().to_string().contains("rotation: not a rotation matrix"));
    let mirror = [-1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0];
    assert!(root_from_engine(OutputFrame::Unity, &mirror, [0.0; 3], rest_root).is_err(), "det -1");
    let e =
        root_from_engine_quaternion(OutputFrame::Unity, [0.0; 4], [0.0; 3], rest_root).unwrap_err();
    assert!(e.to_string().contains("quaternion: length 0"));
    let e =
        root_from_engine(OutputFrame::Unity, &up_m, [f32::NAN, 0.0, 0.0], rest_root).unwrap_err();
    assert!(e.to_string().contains("position"));
    // Angles near pi come back as the same rotation.
    let pi = std::f32::consts::PI;
    for aa in [[pi - 1e-5, 0.0, 0.0], [0.0, 0.0, 1e-4 - pi], [1.8, 1.8, 1.8]] {
        let m = mat_from_aa(aa);
        let back = super::frame::axis_angle_of(&m);
        let m2 = mat_from_aa(back);
        assert!((0..9).all(|i| (m[i] - m2[i]).abs() < 1e-5), "{aa:?} -> {back:?}");
    }
}
