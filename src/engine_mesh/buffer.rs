//! Engine vertex buffers: positions and normals written straight into an interleaved buffer of
//! the engine's vertex struct (position, normal, uv, ...), at a caller-given stride and byte
//! offsets, as f32 or f16, in an [`OutputFrame`], through an optional [`VertexRemap`]. Bytes the
//! layout does not name (the uv, colours, ...) are left as they are; the values are written in the
//! machine's byte order, at any byte offset (no alignment is needed).

use std::sync::Arc;

use half::f16;

use super::frame::OutputFrame;
use super::remap::VertexRemap;
use crate::character::Character;
use crate::error::{Error, Result};

/// The scalar type of a vertex attribute in the buffer (three of them per attribute).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum ScalarFormat {
    /// IEEE single precision, 4 bytes.
    F32,
    /// IEEE half precision (the `half` crate; rounded to nearest even), 2 bytes. Finite up to
    /// 65504: a value beyond is an error, not infinity (Unreal centimetres: 655 m from the origin).
    F16,
}

impl ScalarFormat {
    /// Bytes of one scalar.
    pub fn size(self) -> usize {
        match self {
            ScalarFormat::F32 => 4,
            ScalarFormat::F16 => 2,
        }
    }
    /// Bytes of a 3-vector.
    pub fn vec3_size(self) -> usize {
        3 * self.size()
    }
    fn name(self) -> &'static str {
        match self {
            ScalarFormat::F32 => "f32",
            ScalarFormat::F16 => "f16",
        }
    }
}

/// Where an attribute (3 scalars) lies in each vertex: its byte offset and scalar type.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub struct Attribute {
    /// Byte offset inside the vertex struct (any, alignment is not needed).
    pub offset: usize,
    /// The scalar type.
    pub format: ScalarFormat,
}

/// The layout of an engine's interleaved vertex buffer: vertex `e`'s position (if any) at byte
/// `e * stride + position.offset`, its normal (if any) at `e * stride + normal.offset`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub struct VertexLayout {
    /// Bytes from one vertex to the next.
    pub stride: usize,
    /// The position attribute (posed vertices, translation included), or none.
    pub position: Option<Attribute>,
    /// The normal attribute (area-weighted unit normals of the model mesh), or none.
    pub normal: Option<Attribute>,
    /// The frame positions and normals are written in.
    pub frame: OutputFrame,
}

impl Default for VertexLayout {
    /// Tightly packed f32 positions (stride 12), no normals, SMPL frame.
    fn default() -> Self {
        VertexLayout {
            stride: 12,
            position: Some(Attribute { offset: 0, format: ScalarFormat::F32 }),
            normal: None,
            frame: OutputFrame::Smpl,
        }
    }
}

/// Largest stride accepted, in bytes (far beyond any vertex struct; a larger one is surely a
/// mistake).
pub const MAX_STRIDE: usize = 1 << 16;

/// Largest finite f16 value.
const F16_MAX: f32 = 65504.0;

impl VertexLayout {
    /// Checks the layout: a stride in `1..=MAX_STRIDE`, at least one attribute, each inside the
    /// stride and the two not overlapping. The message names the field.
    pub fn validate(&self) -> Result<()> {
        if self.stride == 0 || self.stride > MAX_STRIDE {
            return Err(Error::InvalidArgument(format!(
                "layout.stride is {}: the bytes from one vertex to the next, 1..={MAX_STRIDE}",
                self.stride
            )));
        }
        if self.position.is_none() && self.normal.is_none() {
            return Err(Error::InvalidArgument(
                "layout: neither position nor normal is written (set a format for one)".into(),
            ));
        }
        for (name, a) in [("position", self.position), ("normal", self.normal)] {
            let Some(a) = a else { continue };
            let end = a.offset.checked_add(a.format.vec3_size());
            if end.is_none_or(|end| end > self.stride) {
                return Err(Error::InvalidArgument(format!(
                    "layout.{name}_offset is {}: its 3 {} values ({} bytes) end past layout.stride {}",
                    a.offset,
                    a.format.name(),
                    a.format.vec3_size(),
                    self.stride
                )));
            }
        }
        if let (Some(p), Some(n)) = (self.position, self.normal) {
            let (p1, n1) = (p.offset + p.format.vec3_size(), n.offset + n.format.vec3_size());
            if p.offset < n1 && n.offset < p1 {
                return Err(Error::InvalidArgument(format!(
                    "layout.normal_offset {} overlaps the position (bytes {}..{p1})",
                    n.offset, p.offset
                )));
            }
        }
        Ok(())
    }

    /// Bytes the buffer of `vertices` vertices needs: `vertices * stride`.
    pub fn buffer_size(&self, vertices: usize) -> Option<usize> {
        vertices.checked_mul(self.stride)
    }
}

/// Writes the vertex buffer of `positions` and `normals` (`[V, 3]` each, SMPL frame: the
/// model's per-vertex outputs) into `out` as `layout` says, engine vertex `e` taking model vertex
/// `remap[e]` (or `e` without a remap). `normals` is needed when the layout has a normal.
/// Validates everything (layout, lengths, the buffer size, f16 range) before writing a byte; does
/// not allocate.
pub fn write_vertex_buffer(
    layout: &VertexLayout,
    remap: Option<&VertexRemap>,
    positions: &[f32],
    normals: Option<&[f32]>,
    out: &mut [u8],
) -> Result<()> {
    check_vertex_buffer(layout, remap, positions, out.len())?;
    let normals = match (layout.normal, normals) {
        (Some(_), None) => {
            return Err(Error::InvalidArgument(
                "the layout has a normal, but no normals were given".into(),
            ))
        }
        (Some(_), Some(n)) if n.len() != positions.len() => {
            return Err(Error::Length {
                what: "normals".into(),
                expected: positions.len(),
                got: n.len(),
            })
        }
        (_, n) => n,
    };
    write_attribute(layout, layout.position, true, remap, positions, out);
    if let Some(n) = normals {
        write_attribute(layout, layout.normal, false, remap, n, out);
    }
    Ok(())
}

/// The checks of [`write_vertex_buffer`] but the normals': the layout, the remap's model, a
/// buffer of `out_len` bytes large enough, positions in f16's range if written as f16. Returns
/// the bytes the buffer needs.
pub(crate) fn check_vertex_buffer(
    layout: &VertexLayout,
    remap: Option<&VertexRemap>,
    positions: &[f32],
    out_len: usize,
) -> Result<usize> {
    layout.validate()?;
    let v = positions.len() / 3;
    if let Some(r) = remap {
        r.check_model(v)?;
    }
    let e = remap.map_or(v, VertexRemap::len);
    let needed = layout.buffer_size(e).ok_or_else(|| {
        Error::InvalidArgument(format!("layout.stride {} is too large", layout.stride))
    })?;
    if out_len < needed {
        return Err(Error::InvalidArgument(format!(
            "vertex buffer: holds {out_len} bytes, {needed} needed ({e} vertices of layout.stride {})",
            layout.stride
        )));
    }
    if let Some(p) = layout.position.filter(|p| p.format == ScalarFormat::F16) {
        let s = layout.frame.scale();
        if let Some(i) = positions.iter().position(|x| (x * s).abs() > F16_MAX) {
            return Err(Error::InvalidArgument(format!(
                "vertex buffer: position value {i} is {} in the {} frame, beyond f16's range \
                 (+-{F16_MAX}) of layout.position_format (offset {})",
                positions[i] * s,
                layout.frame.name(),
                p.offset
            )));
        }
    }
    Ok(needed)
}

/// Writes attribute `attr` (if any) of every engine vertex from `values` (`[V, 3]`), as a point
/// (`point`: scaled) or a direction, after [`check_vertex_buffer`] passed.
pub(crate) fn write_attribute(
    layout: &VertexLayout,
    attr: Option<Attribute>,
    point: bool,
    remap: Option<&VertexRemap>,
    values: &[f32],
    out: &mut [u8],
) {
    let Some(a) = attr else { return };
    let f = layout.frame.factors(point);
    let convert = |v: &[f32]| f.map(|(axis, k)| k * v[axis]);
    let (stride, offset) = (layout.stride, a.offset);
    match a.format {
        ScalarFormat::F32 => scatter(stride, offset, remap, values, out, |v| {
            let [x, y, z] = convert(v).map(f32::to_ne_bytes);
            [x[0], x[1], x[2], x[3], y[0], y[1], y[2], y[3], z[0], z[1], z[2], z[3]]
        }),
        ScalarFormat::F16 => scatter(stride, offset, remap, values, out, |v| {
            let [x, y, z] = convert(v).map(|c| f16::from_f32(c).to_ne_bytes());
            [x[0], x[1], y[0], y[1], z[0], z[1]]
        }),
    }
}

/// Writes `encode(values[m])` (`N` bytes) at byte `offset` of every engine vertex, `m` the model
/// vertex of the engine vertex (the remap's, else the same index). One copy per vertex.
#[inline(always)]
fn scatter<const N: usize>(
    stride: usize,
    offset: usize,
    remap: Option<&VertexRemap>,
    values: &[f32],
    out: &mut [u8],
    encode: impl Fn(&[f32]) -> [u8; N],
) {
    let e = remap.map_or(values.len() / 3, VertexRemap::len);
    let vertices = out[..e * stride].chunks_exact_mut(stride);
    match remap {
        Some(r) => {
            for (vertex, &m) in vertices.zip(r.indices()) {
                let m = 3 * m as usize;
                vertex[offset..offset + N].copy_from_slice(&encode(&values[m..m + 3]));
            }
        }
        None => {
            for (vertex, v) in vertices.zip(values.chunks_exact(3)) {
                vertex[offset..offset + N].copy_from_slice(&encode(v));
            }
        }
    }
}

/// Writes a character's outputs into engine vertex buffers of one layout (and remap), from a
/// `&Character`: it keeps the normals' scratch (`[V, 3]`, allocated once here), so a write does
/// not allocate. One writer per thread (it is `Send`); the remap may be shared.
#[derive(Clone, Debug)]
pub struct EngineMeshWriter {
    layout: VertexLayout,
    remap: Option<Arc<VertexRemap>>,
    /// The model's normals of the last write (empty if the layout has no normal).
    normals: Vec<f32>,
    model_vertices: usize,
}

impl EngineMeshWriter {
    /// A writer of `layout` for characters of models of `model_vertices` vertices (the remap's, if
    /// given). Validates the layout.
    pub fn new(
        model_vertices: usize,
        layout: VertexLayout,
        remap: Option<Arc<VertexRemap>>,
    ) -> Result<EngineMeshWriter> {
        layout.validate()?;
        if let Some(r) = &remap {
            r.check_model(model_vertices)?;
        }
        let normals =
            if layout.normal.is_some() { vec![0.0; 3 * model_vertices] } else { Vec::new() };
        Ok(EngineMeshWriter { layout, remap, normals, model_vertices })
    }

    /// The layout.
    pub fn layout(&self) -> &VertexLayout {
        &self.layout
    }

    /// Number of engine vertices a buffer holds (the remap's, else the model's).
    pub fn num_vertices(&self) -> usize {
        self.remap.as_ref().map_or(self.model_vertices, |r| r.len())
    }

    /// Bytes a buffer needs: vertices times stride.
    pub fn buffer_size(&self) -> usize {
        self.num_vertices() * self.layout.stride
    }

    /// Writes the last step of `character` into `out` (at least [`EngineMeshWriter::buffer_size`]
    /// bytes). On error `out` is unchanged.
    pub fn write(&mut self, character: &Character, out: &mut [u8]) -> Result<()> {
        let v = character.model().num_vertices();
        if v != self.model_vertices {
            return Err(Error::Mismatch(format!(
                "engine mesh writer: made for a model of {} vertices, used with one of {v}",
                self.model_vertices
            )));
        }
        let normals = if self.layout.normal.is_some() {
            character.write_normals(&mut self.normals)?;
            Some(&self.normals[..])
        } else {
            None
        };
        write_vertex_buffer(&self.layout, self.remap.as_deref(), character.vertices(), normals, out)
    }
}
