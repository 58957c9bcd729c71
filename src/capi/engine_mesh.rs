//! Engine meshes and output frames: the vertex remap handle (`dsnet_vertex_remap`), the
//! remapped getters, engine vertex buffers (`dsnet_vertex_layout`) and the output-frame helpers
//! (points, directions, skinning transforms, face winding, the root transform).

use std::ffi::c_int;
use std::sync::Arc;

use super::args;
use super::character::dsnet_character;
use super::dsnet_status;
use super::handle::{with_mut, with_ref};
use super::model::dsnet_model;
use super::status::{guard, guard_value, CResult, Failure};
use crate::character::Character;
use crate::engine_mesh::buffer::{check_vertex_buffer, write_attribute};
use crate::engine_mesh::{
    root_from_engine, root_from_engine_quaternion, root_to_engine, Attribute, OutputFrame,
    ScalarFormat, SmplRoot, VertexLayout, VertexRemap,
};

/// The coordinate frame of an engine's vertex data, for `dsnet_vertex_layout.frame` and the
/// `dsnet_output_frame_*` helpers. Each is a signed axis permutation P times a scale s (C = s P).
#[repr(C)]
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum dsnet_output_frame {
    /// SMPL's own: y up, right-handed, metres (the body faces +z, its left side towards +x).
    Smpl = 0,
    /// Unity: y up, left-handed, metres (forward +z, right +x): (x, y, z) -> (-x, y, z).
    Unity = 1,
    /// Unreal: z up, left-handed, centimetres (forward +X, right +Y): X = 100 z, Y = -100 x,
    /// Z = 100 y.
    Unreal = 2,
}

/// The scalar type of a vertex attribute in an engine vertex buffer (3 of them per attribute),
/// for `dsnet_vertex_layout.position_format` and `.normal_format`.
#[repr(C)]
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum dsnet_vertex_format {
    /// The attribute is not written.
    None = 0,
    /// 32-bit floats (12 bytes per attribute).
    F32 = 1,
    /// IEEE half floats, rounded to nearest even (6 bytes per attribute); values beyond +-65504
    /// are refused (`DSNET_STATUS_INVALID_ARGUMENT`), not written as infinity.
    F16 = 2,
}

/// The layout of an engine's interleaved vertex buffer: engine vertex e's position at byte
/// `e * stride + position_offset`, its normal at `e * stride + normal_offset`, each 3 scalars of
/// its format in the machine's byte order, in `frame`. Offsets need no alignment; bytes the
/// layout does not name (uv, colours, ...) are left as they are. Get the defaults (stride 12,
/// f32 positions at offset 0, no normals, SMPL frame) from `dsnet_vertex_layout_default()`,
/// then change fields.
///
/// Versioned like `dsnet_model_params`: `struct_size` first, new fields at the end. This is the
/// first version, the smallest `struct_size` accepted; a larger one (a newer header) is accepted
/// if every byte beyond this library's struct is zero.
#[repr(C)]
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct dsnet_vertex_layout {
    /// `sizeof(dsnet_vertex_layout)` of the caller's header, as set by
    /// `dsnet_vertex_layout_default()`.
    pub struct_size: usize,
    /// Bytes from one vertex to the next (1 to 65536).
    pub stride: usize,
    /// Byte offset of the position inside a vertex.
    pub position_offset: usize,
    /// Byte offset of the normal inside a vertex.
    pub normal_offset: usize,
    /// The positions' scalars, a `dsnet_vertex_format` value (`DSNET_VERTEX_FORMAT_NONE`: no
    /// position is written).
    pub position_format: c_int,
    /// The normals' scalars, a `dsnet_vertex_format` value (`DSNET_VERTEX_FORMAT_NONE`, the
    /// default: no normal is written).
    pub normal_format: c_int,
    /// The frame of positions and normals, a `dsnet_output_frame` value.
    pub frame: c_int,
    /// Set to 0.
    pub reserved0: c_int,
}

/// The largest `struct_size` considered at all.
const LAYOUT_MAX_SIZE: usize = 4096;

/// The default vertex layout (tightly packed f32 positions, SMPL frame), with `struct_size` set.
#[no_mangle]
pub extern "C" fn dsnet_vertex_layout_default() -> dsnet_vertex_layout {
    let d = dsnet_vertex_layout {
        struct_size: std::mem::size_of::<dsnet_vertex_layout>(),
        stride: 12,
        position_offset: 0,
        normal_offset: 0,
        position_format: dsnet_vertex_format::F32 as c_int,
        normal_format: dsnet_vertex_format::None as c_int,
        frame: dsnet_output_frame::Smpl as c_int,
        reserved0: 0,
    };
    guard_value(d, || d)
}

/// The `dsnet_output_frame` value `code` of the argument `what`.
fn frame_from_code(what: &str, code: c_int) -> CResult<OutputFrame> {
    match code {
        0 => Ok(OutputFrame::Smpl),
        1 => Ok(OutputFrame::Unity),
        2 => Ok(OutputFrame::Unreal),
        other => Err(Failure::invalid(format!(
            "{what} is {other}, not a dsnet_output_frame value (0 SMPL, 1 UNITY, 2 UNREAL)"
        ))),
    }
}

/// The attribute of format `code` (field `what`) at `offset`.
fn attribute(what: &str, code: c_int, offset: usize) -> CResult<Option<Attribute>> {
    let format = match code {
        0 => return Ok(None),
        1 => ScalarFormat::F32,
        2 => ScalarFormat::F16,
        other => {
            return Err(Failure::invalid(format!(
                "layout.{what} is {other}, not a dsnet_vertex_format value (0 NONE, 1 F32, 2 F16)"
            )))
        }
    };
    Ok(Some(Attribute { offset, format }))
}

/// Reads and checks the caller's layout (growth rules as `dsnet_model_params`).
///
/// # Safety
/// A non-null `layout` must point to `struct_size` readable bytes.
unsafe fn read_layout(layout: *const dsnet_vertex_layout) -> CResult<VertexLayout> {
    args::pointer("layout", layout)?;
    // SAFETY: non-null and aligned (checked); every version starts with `struct_size`.
    let size = unsafe { std::ptr::addr_of!((*layout).struct_size).read() };
    let ours = std::mem::size_of::<dsnet_vertex_layout>();
    if !(ours..=LAYOUT_MAX_SIZE).contains(&size) {
        return Err(Failure::invalid(format!(
            "layout.struct_size is {size}: not a dsnet_vertex_layout size (this library's is \
             {ours}); initialize the layout with dsnet_vertex_layout_default()"
        )));
    }
    // SAFETY: the caller guarantees `struct_size` readable bytes (at most LAYOUT_MAX_SIZE).
    let bytes = unsafe { std::slice::from_raw_parts(layout.cast::<u8>(), size) };
    if let Some(at) = bytes[ours..].iter().position(|&b| b != 0) {
        return Err(Failure::invalid(format!(
            "layout.struct_size is {size}, larger than this library's sizeof(dsnet_vertex_layout) \
             {ours}, and byte {} is not zero: fields of a newer version this library does not know",
            ours + at
        )));
    }
    // SAFETY: at least `ours` readable, aligned bytes: a whole struct of integers.
    let l = unsafe { layout.read() };
    let layout = VertexLayout {
        stride: l.stride,
        position: attribute("position_format", l.position_format, l.position_offset)?,
        normal: attribute("normal_format", l.normal_format, l.normal_offset)?,
        frame: frame_from_code("layout.frame", l.frame)?,
    };
    layout.validate()?;
    Ok(layout)
}

/// An engine mesh's vertices as copies of a model's: the map engine vertex -> model vertex.
/// Immutable once made: share it between threads and characters (like a model). It holds no
/// reference to the model; use it with characters of models of the same vertex count.
///
/// Made by `dsnet_vertex_remap_new()`, released by `dsnet_vertex_remap_free()`.
pub struct dsnet_vertex_remap {
    remap: Arc<VertexRemap>,
}

// The C API promises that a remap is shareable between threads.
const _: () = {
    const fn shareable<T: Send + Sync>() {}
    shareable::<dsnet_vertex_remap>()
};

/// Makes the remap of an engine mesh of `model` (engine meshes split vertices at UV seams and
/// hard edges, so an engine vertex is a copy of one model vertex): `indices[e]` (`num_indices`
/// values, at least 1) is the model vertex engine vertex e copies, each less than
/// `dsnet_model_num_vertices()`. Allocates the map once (4 bytes per engine vertex).
///
/// On success stores a new handle in `*out_remap`. Errors: `DSNET_STATUS_INVALID_ARGUMENT` (no
/// indices, or an index out of range: the message names the engine vertex),
/// `DSNET_STATUS_NULL_POINTER`.
#[no_mangle]
pub unsafe extern "C" fn dsnet_vertex_remap_new(
    model: *const dsnet_model,
    indices: *const u32,
    num_indices: usize,
    out_remap: *mut *mut dsnet_vertex_remap,
) -> dsnet_status {
    guard(|| {
        let out = args::out_pointer("out_remap", out_remap)?;
        // SAFETY: the caller passes NULL or a live model handle.
        let model = unsafe { args::handle("model", model) }?;
        if indices.is_null() && num_indices > 0 {
            return Err(Failure::null("indices"));
        }
        // SAFETY: the caller guarantees `num_indices` readable values at `indices`.
        let indices = unsafe { args::input("indices", indices, num_indices) }?;
        let remap = VertexRemap::new(&model.model, indices)?;
        let handle = Box::into_raw(Box::new(dsnet_vertex_remap { remap: Arc::new(remap) }));
        // SAFETY: checked non-null and aligned by `args::out_pointer`; writable by the contract.
        unsafe { out.as_ptr().write(handle) };
        Ok(())
    })
}

/// Releases a remap. NULL is accepted and ignored. No other thread may be using the remap, and it
/// must not be used afterwards (characters hold no reference to it).
#[no_mangle]
pub unsafe extern "C" fn dsnet_vertex_remap_free(remap: *mut dsnet_vertex_remap) {
    guard_value((), || {
        if !remap.is_null() {
            // SAFETY: made by Box::into_raw in `dsnet_vertex_remap_new`, freed once.
            drop(unsafe { Box::from_raw(remap) });
        }
    })
}

/// Number of engine vertices E of the remap (0 if `remap` is NULL); remapped outputs are 3 E
/// values. Any thread (the remap is immutable).
#[no_mangle]
pub unsafe extern "C" fn dsnet_vertex_remap_num_vertices(
    remap: *const dsnet_vertex_remap,
) -> usize {
    guard_value(0, || {
        // SAFETY: the caller passes NULL or a live remap.
        unsafe { args::handle("remap", remap) }.map_or(0, |r| r.remap.len())
    })
}

/// The remap behind a C handle (NULL is `DSNET_STATUS_NULL_POINTER`).
///
/// # Safety
/// `remap` is NULL or a live remap handle.
unsafe fn remap_ref<'a>(remap: *const dsnet_vertex_remap) -> CResult<&'a VertexRemap> {
    // SAFETY: forwarded from the caller.
    Ok(&unsafe { args::handle("remap", remap) }?.remap)
}

/// Copies one output of the last step, remapped to engine order, into the caller's buffer.
///
/// # Safety
/// As the getters: live handles (or NULL), `out` writable for `out_len` values.
unsafe fn copy_remapped(
    character: *const dsnet_character,
    remap: *const dsnet_vertex_remap,
    out: *mut f32,
    out_len: usize,
    get: impl FnOnce(&Character) -> &[f32],
) -> dsnet_status {
    guard(|| {
        // SAFETY: forwarded from the caller.
        let remap = unsafe { remap_ref(remap) }?;
        // SAFETY: forwarded from the caller.
        unsafe {
            with_ref(character, |c| {
                remap.check_model(c.model().num_vertices())?;
                // SAFETY: forwarded from the caller.
                let out = args::output("out", out, out_len, 3 * remap.len())?;
                Ok(remap.gather(get(c), out)?)
            })
        }
    })
}

/// Copies the posed vertices of the last step in the engine mesh's vertex order (3 E values,
/// E = `dsnet_vertex_remap_num_vertices()`: engine vertex e gets model vertex `indices[e]`)
/// into `out_vertices`, which holds `out_len` values. SMPL frame; for another frame or an
/// interleaved buffer use `dsnet_character_write_vertex_buffer()`. The remap must be made for
/// a model of the character's vertex count (else `DSNET_STATUS_MISMATCH`). Allocates nothing.
#[no_mangle]
pub unsafe extern "C" fn dsnet_character_get_vertices_remapped(
    character: *const dsnet_character,
    remap: *const dsnet_vertex_remap,
    out_vertices: *mut f32,
    out_len: usize,
) -> dsnet_status {
    // SAFETY: the caller passes live handles (or NULL) and a writable buffer (or NULL).
    unsafe { copy_remapped(character, remap, out_vertices, out_len, |c| c.vertices()) }
}

/// Copies the dynamic offsets of the last step (rest pose) in the engine mesh's vertex order
/// (3 E values) into `out_offsets`, which holds `out_len` values; as
/// `dsnet_character_get_vertices_remapped()`.
#[no_mangle]
pub unsafe extern "C" fn dsnet_character_get_dynamic_offsets_remapped(
    character: *const dsnet_character,
    remap: *const dsnet_vertex_remap,
    out_offsets: *mut f32,
    out_len: usize,
) -> dsnet_status {
    // SAFETY: the caller passes live handles (or NULL) and a writable buffer (or NULL).
    unsafe { copy_remapped(character, remap, out_offsets, out_len, |c| c.dynamic_offsets()) }
}

/// Copies the normals of the last step in the engine mesh's vertex order (3 E values) into
/// `out_normals`, which holds `out_len` values: the model mesh's area-weighted unit normals, so
/// smooth across the engine's seams (the copies of a vertex get the same normal). Computed on
/// the first request after a step and cached in the character (hence the non-const
/// character, as `dsnet_character_get_normals()`); allocates nothing.
#[no_mangle]
pub unsafe extern "C" fn dsnet_character_get_normals_remapped(
    character: *mut dsnet_character,
    remap: *const dsnet_vertex_remap,
    out_normals: *mut f32,
    out_len: usize,
) -> dsnet_status {
    guard(|| {
        // SAFETY: the caller passes NULL or a live remap.
        let remap = unsafe { remap_ref(remap) }?;
        // SAFETY: the caller passes NULL or a live character handle used by no other thread now.
        unsafe {
            with_mut(character, |c| {
                remap.check_model(c.model().num_vertices())?;
                // SAFETY: the caller guarantees `out_len` writable values at `out_normals`.
                let out = args::output("out_normals", out_normals, out_len, 3 * remap.len())?;
                Ok(remap.gather(c.normals(), out)?)
            })
        }
    })
}

/// Writes the last step's posed vertices (and normals, if the layout has them) straight into an
/// engine's interleaved vertex buffer `out_buffer` of `out_len` bytes, as `layout` says (stride,
/// byte offsets, f32 or f16, output frame: positions scaled and mirrored, normals mirrored), one
/// vertex per engine vertex of `remap` (NULL: the model's vertices in order). Needs
/// `E * layout->stride` bytes (E: the remap's vertex count, else `dsnet_model_num_vertices()`);
/// bytes of a vertex the layout does not name are left as they are. Normals are the model mesh's,
/// computed on the first request after a step and cached in the character (hence non-const).
///
/// Everything is checked first (the layout: `DSNET_STATUS_INVALID_ARGUMENT` naming the field;
/// the buffer size: `DSNET_STATUS_BUFFER_TOO_SMALL` in bytes; f16 range; the remap's model:
/// `DSNET_STATUS_MISMATCH`); on failure the buffer is unchanged. Allocates nothing.
#[no_mangle]
pub unsafe extern "C" fn dsnet_character_write_vertex_buffer(
    character: *mut dsnet_character,
    layout: *const dsnet_vertex_layout,
    remap: *const dsnet_vertex_remap,
    out_buffer: *mut u8,
    out_len: usize,
) -> dsnet_status {
    guard(|| {
        // SAFETY: the caller passes a readable layout of `struct_size` bytes.
        let layout = unsafe { read_layout(layout) }?;
        let remap = if remap.is_null() {
            None
        } else {
            // SAFETY: the caller passes a live remap.
            Some(unsafe { remap_ref(remap) }?)
        };
        // SAFETY: the caller passes NULL or a live character handle used by no other thread now.
        unsafe {
            with_mut(character, |c| {
                let v = c.model().num_vertices();
                if let Some(r) = remap {
                    r.check_model(v)?;
                }
                let e = remap.map_or(v, VertexRemap::len);
                let needed = layout
                    .buffer_size(e)
                    .ok_or_else(|| Failure::invalid("layout.stride is too large"))?;
                // SAFETY: the caller guarantees `out_len` writable bytes at `out_buffer`.
                let out = args::output("out_buffer", out_buffer, out_len, needed)?;
                check_vertex_buffer(&layout, remap, c.vertices(), out.len())?;
                // Two passes over the buffer: the positions, then the normals (cached in the
                // character, so computed without scratch); everything was checked above.
                write_attribute(&layout, layout.position, true, remap, c.vertices(), out);
                if layout.normal.is_some() {
                    write_attribute(&layout, layout.normal, false, remap, c.normals(), out);
                }
                Ok(())
            })
        }
    })
}

/// Checks an input of whole rows and an output at least as long, not overlapping.
///
/// # Safety
/// `input` points to `in_len` readable values, `out` to `out_len` writable ones (or NULL).
unsafe fn rows<'a>(
    what: &str,
    input: *const f32,
    in_len: usize,
    out: *mut f32,
    out_len: usize,
    width: usize,
) -> CResult<(&'a [f32], &'a mut [f32])> {
    if !in_len.is_multiple_of(width) {
        return Err(Failure::new(
            dsnet_status::WrongLength,
            format!("{what}: {in_len} values, not whole rows of {width}"),
        ));
    }
    args::check_disjoint(what, input, in_len, "out", out, out_len.min(in_len))?;
    // SAFETY: forwarded from the caller.
    let input = unsafe { args::input(what, input, in_len) }?;
    // SAFETY: forwarded from the caller; disjoint from the input (checked).
    let out = unsafe { args::output("out", out, out_len, in_len) }?;
    Ok((input, out))
}

/// Converts points (`len` values, 3 per point, SMPL frame, metres) into `frame` (engine axes and
/// units) in `out`, which holds `out_len` values. Pure function: any thread, allocates nothing.
#[no_mangle]
pub unsafe extern "C" fn dsnet_output_frame_convert_points(
    frame: c_int,
    points: *const f32,
    len: usize,
    out: *mut f32,
    out_len: usize,
) -> dsnet_status {
    guard(|| {
        let f = frame_from_code("frame", frame)?;
        // SAFETY: forwarded from the caller.
        let (input, out) = unsafe { rows("points", points, len, out, out_len, 3) }?;
        Ok(f.convert_points(input, out)?)
    })
}

/// Converts directions (normals, offsets' directions; `len` values, 3 each, SMPL frame) into
/// `frame`'s axes, mirrored and permuted but not scaled, in `out` (`out_len` values). Pure
/// function: any thread, allocates nothing.
#[no_mangle]
pub unsafe extern "C" fn dsnet_output_frame_convert_directions(
    frame: c_int,
    directions: *const f32,
    len: usize,
    out: *mut f32,
    out_len: usize,
) -> dsnet_status {
    guard(|| {
        let f = frame_from_code("frame", frame)?;
        // SAFETY: forwarded from the caller.
        let (input, out) = unsafe { rows("directions", directions, len, out, out_len, 3) }?;
        Ok(f.convert_directions(input, out)?)
    })
}

/// Converts row-major 4x4 transforms (`len` values, 16 each: skinning transforms, SMPL frame)
/// into `frame`: T' = C T C^-1 (rotation block P R P^T, translation s P t), so T' maps rest
/// points converted by `dsnet_output_frame_convert_points()` to posed points converted the same
/// way. Pure function: any thread, allocates nothing.
#[no_mangle]
pub unsafe extern "C" fn dsnet_output_frame_convert_transforms(
    frame: c_int,
    transforms: *const f32,
    len: usize,
    out: *mut f32,
    out_len: usize,
) -> dsnet_status {
    guard(|| {
        let f = frame_from_code("frame", frame)?;
        // SAFETY: forwarded from the caller.
        let (input, out) = unsafe { rows("transforms", transforms, len, out, out_len, 16) }?;
        Ok(f.convert_transforms(input, out)?)
    })
}

/// 1 if `frame` has the other handedness than SMPL (Unity, Unreal: the mesh is mirrored, so a
/// triangle's winding must be reversed), 0 if not, -1 for a value that is no `dsnet_output_frame`.
/// Pure function: any thread, allocates nothing.
#[no_mangle]
pub extern "C" fn dsnet_output_frame_flips_winding(frame: c_int) -> c_int {
    guard_value(-1, || match frame_from_code("frame", frame) {
        Ok(f) => c_int::from(f.flips_handedness()),
        Err(_) => -1,
    })
}

/// Puts triangles (`len` indices, 3 per triangle, counter-clockwise seen from outside in SMPL's
/// frame, e.g. an engine mesh's index buffer built on the model) into `frame`'s winding, in
/// place: (a, b, c) becomes (a, c, b) when the frame flips handedness, so that with positions
/// converted to `frame`, (v1 - v0) x (v2 - v0) points out of the body again (a left-handed
/// engine's front faces: clockwise seen from the camera). Pure function, allocates nothing.
#[no_mangle]
pub unsafe extern "C" fn dsnet_output_frame_fix_winding(
    frame: c_int,
    faces: *mut u32,
    len: usize,
) -> dsnet_status {
    guard(|| {
        let f = frame_from_code("frame", frame)?;
        if !len.is_multiple_of(3) {
            return Err(Failure::new(
                dsnet_status::WrongLength,
                format!("faces: {len} indices, not whole triangles (a multiple of 3)"),
            ));
        }
        // SAFETY: the caller guarantees `len` readable and writable values at `faces`.
        let faces = unsafe { args::output("faces", faces, len, len) }?;
        if f.flips_handedness() {
            faces.chunks_exact_mut(3).for_each(|t| t.swap(1, 2));
        }
        Ok(())
    })
}

/// Copies the model's faces (3 F values) in `frame`'s winding (see
/// `dsnet_output_frame_fix_winding()`) into `out_faces`, which holds `out_len` values. Any
/// thread (the model is shared), allocates nothing.
#[no_mangle]
pub unsafe extern "C" fn dsnet_model_faces_in_frame(
    model: *const dsnet_model,
    frame: c_int,
    out_faces: *mut u32,
    out_len: usize,
) -> dsnet_status {
    guard(|| {
        let f = frame_from_code("frame", frame)?;
        // SAFETY: the caller passes NULL or a live model handle.
        let m = unsafe { args::handle("model", model) }?;
        let faces = m.model.faces();
        // SAFETY: the caller guarantees `out_len` writable values at `out_faces`.
        let out = unsafe { args::output("out_faces", out_faces, out_len, 3 * faces.len()) }?;
        for (o, t) in out.chunks_exact_mut(3).zip(faces) {
            o.copy_from_slice(t);
            if f.flips_handedness() {
                o.swap(1, 2);
            }
        }
        Ok(())
    })
}

/// Reads `N` values from a C array argument (non-null).
///
/// # Safety
/// A non-null `ptr` points to `N` readable values.
unsafe fn array<const N: usize>(what: &str, ptr: *const f32) -> CResult<[f32; N]> {
    if ptr.is_null() {
        return Err(Failure::null(what));
    }
    // SAFETY: forwarded from the caller.
    let s = unsafe { args::input(what, ptr, N) }?;
    Ok(s.try_into().expect("N values"))
}

/// Writes `values` to the C output array `ptr` of `N` values.
///
/// # Safety
/// A non-null `ptr` points to `N` writable values.
unsafe fn write_array<const N: usize>(what: &str, ptr: *mut f32, values: [f32; N]) -> CResult<()> {
    // SAFETY: forwarded from the caller.
    let out = unsafe { args::output(what, ptr, N, N) }?;
    out.copy_from_slice(&values);
    Ok(())
}

/// Stores an SMPL root into the caller's two out-arrays (checked for overlap first).
///
/// # Safety
/// Non-null pointers point to 3 writable values each.
unsafe fn store_root(
    root: CResult<SmplRoot>,
    out_root: *mut f32,
    out_transl: *mut f32,
) -> CResult<()> {
    args::check_disjoint("out_root_pose", out_root, 3, "out_transl", out_transl, 3)?;
    args::pointer("out_root_pose", out_root.cast_const())?;
    args::pointer("out_transl", out_transl.cast_const())?;
    let root = root?;
    // SAFETY: forwarded from the caller.
    unsafe { write_array("out_root_pose", out_root, root.axis_angle) }?;
    // SAFETY: as above.
    unsafe { write_array("out_transl", out_transl, root.transl) }
}

/// Converts an engine root transform into SMPL's root pose and translation, so that the model
/// sees the root motion in its own frame (its dynamics depend on the body's world velocity: pass
/// the world motion in through the pose, do not move a standing body afterwards).
///
/// `rotation` (9 floats, row-major 3x3 acting on column vectors, v' = R v; Unreal's FMatrix is
/// the transpose) is the pelvis's world orientation relative to the rest pose, in `frame`'s axes;
/// `position` (3 floats, `frame`'s units) the pelvis's world position; `rest_root` (3 floats,
/// metres) the character's rest root joint (the first 3 values of
/// `dsnet_character_get_rest_joints()`). Writes the root's axis-angle triple (`pose[0..3]`) to
/// `out_root_pose` and the translation to `out_transl` (3 floats each). Stepping with them puts the
/// pelvis at `position` turned by `rotation` (in `frame`); `dsnet_root_to_engine()` is the inverse.
/// Errors: a rotation that is not orthonormal with determinant +1 (within 1e-3) or non-finite
/// input: `DSNET_STATUS_INVALID_ARGUMENT` / `DSNET_STATUS_NON_FINITE`. Pure function: any thread,
/// allocates nothing.
#[no_mangle]
pub unsafe extern "C" fn dsnet_root_from_engine(
    frame: c_int,
    rotation: *const f32,
    position: *const f32,
    rest_root: *const f32,
    out_root_pose: *mut f32,
    out_transl: *mut f32,
) -> dsnet_status {
    guard(|| {
        let f = frame_from_code("frame", frame)?;
        // SAFETY: the caller passes arrays of 9, 3 and 3 readable values.
        let (r, p, j) = unsafe {
            (
                array::<9>("rotation", rotation)?,
                array::<3>("position", position)?,
                array("rest_root", rest_root)?,
            )
        };
        // SAFETY: the caller passes two arrays of 3 writable values.
        unsafe {
            store_root(root_from_engine(f, &r, p, j).map_err(Into::into), out_root_pose, out_transl)
        }
    })
}

/// As `dsnet_root_from_engine()` with the rotation as a quaternion `(x, y, z, w)` (4 floats) in
/// `frame`'s axes, rotating v to q v q^-1 (Unity's `Quaternion * Vector3`, Unreal's
/// `FQuat::RotateVector`); normalized first, it must not be zero.
#[no_mangle]
pub unsafe extern "C" fn dsnet_root_from_engine_quaternion(
    frame: c_int,
    quaternion: *const f32,
    position: *const f32,
    rest_root: *const f32,
    out_root_pose: *mut f32,
    out_transl: *mut f32,
) -> dsnet_status {
    guard(|| {
        let f = frame_from_code("frame", frame)?;
        // SAFETY: the caller passes arrays of 4, 3 and 3 readable values.
        let (q, p, j) = unsafe {
            (
                array::<4>("quaternion", quaternion)?,
                array::<3>("position", position)?,
                array("rest_root", rest_root)?,
            )
        };
        let root = root_from_engine_quaternion(f, q, p, j).map_err(Into::into);
        // SAFETY: the caller passes two arrays of 3 writable values.
        unsafe { store_root(root, out_root_pose, out_transl) }
    })
}

/// The inverse of `dsnet_root_from_engine()`: the engine root transform of SMPL's root pose
/// triple `root_pose` (3 floats, axis-angle) and translation `transl` (3 floats, metres) for a
/// character whose rest root joint is `rest_root`: the pelvis's world rotation (9 floats,
/// row-major, `frame`'s axes) into `out_rotation` and its position (3 floats, `frame`'s units)
/// into `out_position`. Pure function: any thread, allocates nothing.
#[no_mangle]
pub unsafe extern "C" fn dsnet_root_to_engine(
    frame: c_int,
    root_pose: *const f32,
    transl: *const f32,
    rest_root: *const f32,
    out_rotation: *mut f32,
    out_position: *mut f32,
) -> dsnet_status {
    guard(|| {
        let f = frame_from_code("frame", frame)?;
        // SAFETY: the caller passes three arrays of 3 readable values.
        let (a, t, j) = unsafe {
            (
                array::<3>("root_pose", root_pose)?,
                array::<3>("transl", transl)?,
                array("rest_root", rest_root)?,
            )
        };
        args::check_disjoint("out_rotation", out_rotation, 9, "out_position", out_position, 3)?;
        args::pointer("out_rotation", out_rotation.cast_const())?;
        args::pointer("out_position", out_position.cast_const())?;
        let (r, p) = root_to_engine(f, a, t, j)?;
        // SAFETY: the caller passes arrays of 9 and 3 writable values.
        unsafe { write_array("out_rotation", out_rotation, r) }?;
        // SAFETY: as above.
        unsafe { write_array("out_position", out_position, p) }
    })
}
