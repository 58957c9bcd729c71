//! Quick start: the embedded demo body with the embedded demo dynamics (or files given on the
//! command line) through a short motion — a walk with a jump — printing per-frame timing of the
//! full step (SMPL + dynamics), the kernel level in use and the largest dynamic offset.
//!
//! Run: `cargo run --release --example quickstart [-- OPTIONS]`
//!
//! Options:
//! - `--body PATH`: a `*.body.safetensors` file (default: the embedded demo body);
//! - `--dynamics PATH|demo|demo-z100|none`: a `*.dsnet.safetensors` file made for the body, an
//!   embedded demo dynamics model (with the demo body), or none (plain SMPL); default `demo`;
//! - `--frames N`: frames to run (default 240, 4 s at 60 fps);
//! - `--out DIR`: where the walk's caches go (default `target/quickstart`): `walk.pc2` (the posed
//!   vertices, for Blender's Mesh Cache modifier) and `walk.npz` (vertices, dynamic offsets,
//!   faces, fps: `python -m dsnet preview target/quickstart/walk.npz` draws it); `none` skips them.
//!
//! The kernel level is the best the CPU has unless `DSNET_ISA` (scalar, avx2, avx512, neon) says
//! otherwise.

use dsnet::character::Character;
use dsnet::demo::dynamics::DemoLatent;
use dsnet::model::{Model, ModelParams};
use std::path::PathBuf;
use std::sync::Arc;
use std::time::Instant;

const FPS: f32 = 60.0;

/// Where the jump happens (seconds): crouch, flight, landing.
const JUMP_START: f32 = 2.0;
const JUMP_FLIGHT: f32 = 2.25;
const JUMP_LAND: f32 = 2.75;
const JUMP_END: f32 = 3.0;
/// Jump height (metres).
const JUMP_HEIGHT: f32 = 0.35;

/// Command-line options.
struct Options {
    body: Option<PathBuf>,
    dynamics: Option<String>,
    frames: usize,
    out: Option<PathBuf>,
}

fn usage() -> String {
    "usage: quickstart [--body PATH] [--dynamics PATH|demo|demo-z100|none] [--frames N] [--out DIR|none]"
        .into()
}

fn parse_args() -> Result<Options, String> {
    let mut options = Options {
        body: None,
        dynamics: Some("demo".into()),
        frames: 240,
        out: Some(PathBuf::from("target/quickstart")),
    };
    let mut args = std::env::args().skip(1);
    while let Some(arg) = args.next() {
        let mut value = || args.next().ok_or_else(|| format!("{arg} needs a value\n{}", usage()));
        match arg.as_str() {
            "--body" => options.body = Some(PathBuf::from(value()?)),
            "--dynamics" => {
                let v = value()?;
                options.dynamics = if v == "none" { None } else { Some(v) };
            }
            "--frames" => {
                let v = value()?;
                options.frames = v
                    .parse()
                    .ok()
                    .filter(|&n| n > 0)
                    .ok_or_else(|| format!("--frames {v}: expected a positive count"))?;
            }
            "--out" => {
                let v = value()?;
                options.out = if v == "none" { None } else { Some(PathBuf::from(v)) };
            }
            "-h" | "--help" => return Err(usage()),
            other => return Err(format!("unknown argument {other}\n{}", usage())),
        }
    }
    Ok(options)
}

/// Loads the model the options name.
fn load(options: &Options) -> dsnet::Result<Model> {
    let params = ModelParams::default();
    match (&options.body, options.dynamics.as_deref()) {
        (None, Some(name)) if DemoLatent::from_name(name).is_some() => Model::demo_with_dynamics(
            DemoLatent::from_name(name).unwrap_or(DemoLatent::Z8),
            &params,
        ),
        (body, dynamics) => {
            let dynamics = dynamics.map(PathBuf::from);
            Model::load(body.as_deref(), dynamics.as_deref(), &params)
        }
    }
}

/// The motion at time `t`: a walk on SMPL's joint indices (hips and knees swing, arms
/// counter-swing, every joint sways a little as in captured motion, so every pose blend shape
/// row is used), with a jump: a crouch, a flight along a parabola and a landing.
fn motion(t: f32, num_joints: usize, pose: &mut [f32], transl: &mut [f32; 3]) {
    for (i, p) in pose.iter_mut().enumerate() {
        *p = 0.05 * (3.0 * t + 0.9 * i as f32).sin();
    }
    let set = |pose: &mut [f32], j: usize, axis: usize, v: f32| {
        if j < num_joints {
            pose[3 * j + axis] += v;
        }
    };
    let jumping = (JUMP_START..JUMP_END).contains(&t);
    // Walk: its swing fades out during the jump.
    let swing = if jumping { 0.0 } else { 1.0 };
    let s = swing * (2.0 * std::f32::consts::PI * t).sin();
    set(pose, 1, 0, 0.5 * s); // left_hip about x
    set(pose, 2, 0, -0.5 * s); // right_hip
    set(pose, 4, 0, 0.6 * (0.5 + 0.5 * s) * swing); // left_knee bends
    set(pose, 5, 0, 0.6 * (0.5 - 0.5 * s) * swing); // right_knee
    set(pose, 16, 0, -0.4 * s); // left_shoulder counter-swing
    set(pose, 17, 0, 0.4 * s); // right_shoulder
    set(pose, 18, 1, -0.3); // elbows slightly bent
    set(pose, 19, 1, 0.3);
    set(pose, 3, 1, 0.1 * s); // spine twist
    set(pose, 15, 1, -0.05 * s); // head counter-twist

    // Jump: crouch (hips and knees bend, the root sinks), fly (legs extend, arms up), land (bend
    // again), stand up.
    let mut height = 0.0;
    if jumping {
        let crouch = if t < JUMP_FLIGHT {
            ((t - JUMP_START) / (JUMP_FLIGHT - JUMP_START)).min(1.0)
        } else if t >= JUMP_LAND {
            1.0 - (t - JUMP_LAND) / (JUMP_END - JUMP_LAND)
        } else {
            0.0
        };
        let bend = 0.9 * crouch;
        for hip in [1, 2] {
            set(pose, hip, 0, -bend);
        }
        for knee in [4, 5] {
            set(pose, knee, 0, 2.0 * bend);
        }
        for ankle in [7, 8] {
            set(pose, ankle, 0, -bend);
        }
        if (JUMP_FLIGHT..JUMP_LAND).contains(&t) {
            let u = (t - JUMP_FLIGHT) / (JUMP_LAND - JUMP_FLIGHT);
            height = 4.0 * JUMP_HEIGHT * u * (1.0 - u);
            set(pose, 16, 2, -1.2 * (1.0 - (2.0 * u - 1.0).abs())); // arms swing up
            set(pose, 17, 2, 1.2 * (1.0 - (2.0 * u - 1.0).abs()));
        }
        height -= 0.25 * bend;
    }
    // Forward at 1.2 m/s while walking, slower through the jump.
    let forward = 1.2 * t.min(JUMP_START)
        + 0.8 * (t.clamp(JUMP_START, JUMP_END) - JUMP_START)
        + 1.2 * (t - JUMP_END).max(0.0);
    *transl = [0.0, height, forward];
}

/// The `p` quantile (0..=1) of sorted values.
fn quantile(sorted: &[f64], p: f64) -> f64 {
    sorted[((sorted.len() - 1) as f64 * p).round() as usize]
}

mod caches {
    //! The walk's caches: a PC2 of the posed vertices and an uncompressed NumPy `.npz` (a zip of
    //! `.npy` files, stored, with CRC-32s) of vertices, dynamic offsets, faces and the frame rate,
    //! streamed frame by frame into temporary files and assembled at the end.

    use dsnet::model::Model;
    use std::fs::File;
    use std::io::{BufWriter, Read, Seek, SeekFrom, Write};
    use std::path::{Path, PathBuf};

    pub struct Caches {
        dir: PathBuf,
        pc2: BufWriter<File>,
        vertices: BufWriter<File>,
        offsets: BufWriter<File>,
        frames: usize,
        fps: f32,
    }

    /// A temporary file to write and read back.
    fn scratch(path: &Path) -> std::io::Result<File> {
        std::fs::OpenOptions::new().read(true).write(true).create(true).truncate(true).open(path)
    }

    fn le(values: &[f32], out: &mut impl Write) -> std::io::Result<()> {
        let bytes: Vec<u8> = values.iter().flat_map(|v| v.to_le_bytes()).collect();
        out.write_all(&bytes)
    }

    impl Caches {
        pub fn create(dir: &Path, fps: f32) -> std::io::Result<Caches> {
            std::fs::create_dir_all(dir)?;
            let mut pc2 = BufWriter::new(File::create(dir.join("walk.pc2"))?);
            pc2.write_all(&[0u8; 32])?; // the header, once the frame count is known
            Ok(Caches {
                dir: dir.to_path_buf(),
                pc2,
                vertices: BufWriter::new(scratch(&dir.join(".walk.vertices.part"))?),
                offsets: BufWriter::new(scratch(&dir.join(".walk.offsets.part"))?),
                frames: 0,
                fps,
            })
        }

        pub fn write(&mut self, vertices: &[f32], offsets: &[f32]) -> std::io::Result<()> {
            le(vertices, &mut self.pc2)?;
            le(vertices, &mut self.vertices)?;
            le(offsets, &mut self.offsets)?;
            self.frames += 1;
            Ok(())
        }

        pub fn finish(self, model: &Model) -> std::io::Result<(PathBuf, PathBuf)> {
            let v = model.num_vertices();
            let mut pc2 = self.pc2.into_inner().map_err(|e| e.into_error())?;
            pc2.seek(SeekFrom::Start(0))?;
            let mut head = b"POINTCACHE2\0".to_vec();
            head.extend_from_slice(&1i32.to_le_bytes());
            head.extend_from_slice(&(v as i32).to_le_bytes());
            head.extend_from_slice(&0f32.to_le_bytes());
            head.extend_from_slice(&1f32.to_le_bytes());
            head.extend_from_slice(&(self.frames as i32).to_le_bytes());
            pc2.write_all(&head)?;
            pc2.flush()?;
            let mut parts = Vec::new();
            for (name, w) in [("vertices", self.vertices), ("dynamic_offsets", self.offsets)] {
                let mut f = w.into_inner().map_err(|e| e.into_error())?;
                f.seek(SeekFrom::Start(0))?;
                let mut data = Vec::new();
                f.read_to_end(&mut data)?;
                parts.push((name, npy("<f4", &format!("({}, {v}, 3)", self.frames), &data)));
            }
            let faces: Vec<u8> =
                model.faces().iter().flatten().flat_map(|&i| (i as i32).to_le_bytes()).collect();
            parts.push(("faces", npy("<i4", &format!("({}, 3)", faces.len() / 12), &faces)));
            parts.push(("fps", npy("<f4", "()", &self.fps.to_le_bytes())));
            let npz_path = self.dir.join("walk.npz");
            let mut zip = BufWriter::new(File::create(&npz_path)?);
            let mut central = Vec::new();
            let mut offset = 0u32;
            for (name, data) in &parts {
                let file_name = format!("{name}.npy");
                let crc = crc32(data);
                let local = local_header(&file_name, crc, data.len() as u32);
                zip.write_all(&local)?;
                zip.write_all(data)?;
                central.extend(central_header(&file_name, crc, data.len() as u32, offset));
                offset += (local.len() + data.len()) as u32;
            }
            let end = end_record(parts.len() as u16, central.len() as u32, offset);
            zip.write_all(&central)?;
            zip.write_all(&end)?;
            zip.flush()?;
            std::fs::remove_file(self.dir.join(".walk.vertices.part"))?;
            std::fs::remove_file(self.dir.join(".walk.offsets.part"))?;
            Ok((self.dir.join("walk.pc2"), npz_path))
        }
    }

    /// A `.npy` file (format 1.0) of little-endian `descr` values of `shape`.
    fn npy(descr: &str, shape: &str, data: &[u8]) -> Vec<u8> {
        let mut header =
            format!("{{'descr': '{descr}', 'fortran_order': False, 'shape': {shape}, }}");
        while (10 + header.len() + 1) % 64 != 0 {
            header.push(' ');
        }
        header.push('\n');
        let mut out = b"\x93NUMPY\x01\x00".to_vec();
        out.extend_from_slice(&(header.len() as u16).to_le_bytes());
        out.extend_from_slice(header.as_bytes());
        out.extend_from_slice(data);
        out
    }

    fn crc32(data: &[u8]) -> u32 {
        let mut table = [0u32; 256];
        for (i, t) in table.iter_mut().enumerate() {
            let mut c = i as u32;
            for _ in 0..8 {
                c = if c & 1 != 0 { 0xEDB8_8320 ^ (c >> 1) } else { c >> 1 };
            }
            *t = c;
        }
        !data.iter().fold(!0u32, |c, &b| table[((c ^ b as u32) & 0xff) as usize] ^ (c >> 8))
    }

    fn local_header(name: &str, crc: u32, size: u32) -> Vec<u8> {
        let mut h = 0x0403_4b50u32.to_le_bytes().to_vec();
        h.extend_from_slice(&[20, 0, 0, 0, 0, 0, 0, 0, 0x21, 0]); // version, flags, stored, time, date
        h.extend_from_slice(&crc.to_le_bytes());
        h.extend_from_slice(&size.to_le_bytes());
        h.extend_from_slice(&size.to_le_bytes());
        h.extend_from_slice(&(name.len() as u16).to_le_bytes());
        h.extend_from_slice(&0u16.to_le_bytes());
        h.extend_from_slice(name.as_bytes());
        h
    }

    fn central_header(name: &str, crc: u32, size: u32, offset: u32) -> Vec<u8> {
        let mut h = 0x0201_4b50u32.to_le_bytes().to_vec();
        h.extend_from_slice(&[20, 0, 20, 0, 0, 0, 0, 0, 0, 0, 0x21, 0]);
        h.extend_from_slice(&crc.to_le_bytes());
        h.extend_from_slice(&size.to_le_bytes());
        h.extend_from_slice(&size.to_le_bytes());
        h.extend_from_slice(&(name.len() as u16).to_le_bytes());
        h.extend_from_slice(&[0; 8]); // extra, comment, disk, internal attributes
        h.extend_from_slice(&0u32.to_le_bytes()); // external attributes
        h.extend_from_slice(&offset.to_le_bytes());
        h.extend_from_slice(name.as_bytes());
        h
    }

    fn end_record(entries: u16, size: u32, offset: u32) -> Vec<u8> {
        let mut h = 0x0605_4b50u32.to_le_bytes().to_vec();
        h.extend_from_slice(&[0, 0, 0, 0]);
        h.extend_from_slice(&entries.to_le_bytes());
        h.extend_from_slice(&entries.to_le_bytes());
        h.extend_from_slice(&size.to_le_bytes());
        h.extend_from_slice(&offset.to_le_bytes());
        h.extend_from_slice(&0u16.to_le_bytes());
        h
    }
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let options = match parse_args() {
        Ok(options) => options,
        Err(message) => {
            eprintln!("{message}");
            std::process::exit(2);
        }
    };
    let t0 = Instant::now();
    let model = Arc::new(load(&options)?);
    let load_time = t0.elapsed();
    println!(
        "body: {} ({} vertices, {} joints, {} triangles, {} shape coefficients)",
        options.body.as_ref().map_or("embedded demo body".into(), |p| p.display().to_string()),
        model.num_vertices(),
        model.num_joints(),
        model.num_faces(),
        model.num_betas(),
    );
    println!(
        "dynamics: {} (latent {}, {} input features), loaded in {:.1} ms; kernels: {}",
        options.dynamics.as_deref().unwrap_or("none (plain SMPL)"),
        model.latent_width(),
        model.feature_width(),
        load_time.as_secs_f64() * 1e3,
        model.kernels().isa(),
    );

    let mut character = Character::new(model.clone(), &[0.8, -0.4])?;
    let mut pose = vec![0.0f32; 3 * model.num_joints()];
    let mut transl = [0.0f32; 3];
    let frames = options.frames;
    let mut times = Vec::with_capacity(frames);
    let mut largest = (0.0f32, 0usize, 0usize); // (|offset| m, frame, vertex)
    let mut lowest = f32::INFINITY;
    let mut caches = match &options.out {
        Some(dir) => Some(caches::Caches::create(dir, FPS)?),
        None => None,
    };
    for frame in 0..frames {
        let t = frame as f32 / FPS;
        motion(t, model.num_joints(), &mut pose, &mut transl);
        let start = Instant::now();
        character.step(&pose, &transl)?;
        times.push(start.elapsed().as_secs_f64() * 1e6);
        let vertices = character.vertices();
        if let Some(c) = &mut caches {
            c.write(vertices, character.dynamic_offsets())?;
        }
        lowest =
            lowest.min(vertices.iter().skip(1).step_by(3).fold(f32::INFINITY, |a, &b| a.min(b)));
        for (v, d) in character.dynamic_offsets().chunks_exact(3).enumerate() {
            let norm = (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt();
            if norm > largest.0 {
                largest = (norm, frame, v);
            }
        }
    }
    times.sort_by(|a, b| a.total_cmp(b));
    let mean = times.iter().sum::<f64>() / times.len() as f64;
    let what = if frames as f32 / FPS > JUMP_START {
        format!("a walk with a {JUMP_HEIGHT} m jump at {JUMP_START} s")
    } else {
        "a walk".to_string()
    };
    println!(
        "{frames} frames at {FPS} fps ({what}): per-frame full step median {:.1} us, p95 {:.1} us, \
         mean {mean:.1} us, min {:.1} us, max {:.1} us (first frame included)",
        quantile(&times, 0.5),
        quantile(&times, 0.95),
        times[0],
        times[times.len() - 1],
    );
    if model.has_dynamics() {
        println!(
            "largest dynamic offset: {:.2} cm (vertex {}, frame {}, t = {:.2} s)",
            100.0 * largest.0,
            largest.2,
            largest.1,
            largest.1 as f32 / FPS
        );
    }
    println!(
        "last frame: root joint at {:?}, lowest vertex y over the motion {lowest:.3} m",
        &character.joints()[..3]
    );
    if let Some(c) = caches {
        let (pc2, npz) = c.finish(&model)?;
        println!("wrote {} (posed vertices: Blender's Mesh Cache modifier, y up)", pc2.display());
        println!(
            "wrote {} (see it: python -m dsnet preview {} -o walk.png)",
            npz.display(),
            npz.display()
        );
    }
    Ok(())
}
