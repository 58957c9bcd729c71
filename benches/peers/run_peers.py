#!/usr/bin/env python3
"""libdsnet against its peers, in one run: the same full-size DSNet in PyTorch eager and in ONNX
Runtime, timed one frame per character on ONE thread beside libdsnet (through its ctypes binding).

What is built (the demo architecture, read from libdsnet's own demo files, so shapes, operators and
weights are exactly libdsnet's):

    research features (204) -> LSTM 204->16 -> LSTM 16->16 -> Dense 16->z
    -> decoder: Dense z->27*32 relu, 4x (upsample [V_fine, V_coarse] sparse, ChebConv K=6 relu+bias:
       32->32 on 108, 32->16 on 431, 16->16 on 1723, 16->16 on 6890), ChebConv 16->3 (no bias) with
       the 27-vertex graph embedded in a 6890 operator -> denormalize
    -> SMPL as smplx computes it (shape and pose blend shapes with dense posedirs 207x20670, dense
       joint regressor, LBS with dense [6890, 24] weights) with the dynamic offsets added to the
       rest-pose offsets, on the 6890-vertex demo body.

Sparse operators are gather + index_add (they export to ONNX as Gather + ScatterND/ScatterElements
with reduction add). The ONNX model is the same torch module exported with torch.onnx.

Before timing, the torch model is checked against libdsnet (posed vertices over the first frames of
the walk, research start-up policy included) so that the comparison is of the same computation.

Also timed beside them, at the best kernel level (PEER_MODES): libdsnet with int8 pose blend shapes
on one thread, and one character's frame on two cores (`threads=2, parallel_step=True`) in f32 and
int8. Before timing, over a whole cycle of the walk, the int8 vertices are checked to be within the
error docs/KERNELS.md states (1e-4 m) of f32 and the two-core vertices to equal the one-thread ones
bit for bit; the script stops otherwise.

Also timed: SMPL alone (smplx-style in torch, the ONNX export of it, libdsnet body-only) and the
slides' network (Dense 64 -> LSTM 128 -> batch norm -> Dense 60 -> Dense 100, from
tests/fixtures/keras_small.dsnet.safetensors).

Usage (from the repository root; needs target/release/libdsnet.so: `cargo build --release --lib`):

    python benches/peers/run_peers.py                     # print the table
    python benches/peers/run_peers.py --write-doc docs/PERFORMANCE.md   # also write the doc
                                                          # (with criterion medians if present)

See benches/peers/README.md (and run_peers.sh for a self-installing venv).
"""

from __future__ import annotations

import argparse
import ctypes
import datetime
import json
import os
import platform
import statistics
import struct
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[2]
BETAS = [0.5, -0.2, 0.1, 0.3]
CYCLE = 60
# libdsnet modes timed beside the one-thread f32 rows, at the best level only (issue 14): the
# variant suffix of the criterion ids (benches/pipeline.rs PRECISIONS) and the dsnet.Model keywords
# that load the mode. `-2t`: one character's frame on two cores (`ModelParams::parallel_step`).
PEER_MODES = {
    "int8pbs": {"pose_blend_shapes": "int8"},
    "2t": {"threads": 2, "parallel_step": True},
    "int8pbs-2t": {"pose_blend_shapes": "int8", "threads": 2, "parallel_step": True},
}
# Largest vertex difference of int8 pose blend shapes to f32 the cross-check accepts: the bound
# docs/KERNELS.md (*int8 pose blend shapes*) states and tests/kernels/kernels_int8.rs asserts for
# the demo walk (100 µm, the goal of issue 14; 81.3 µm measured). The dynamics do not read the
# pose blend shapes, so the full pipeline's dynamic offsets are the f32 ones and the difference is
# SMPL's alone.
INT8_TOLERANCE_M = 1e-4
# Frames of the walk the modes are checked over before timing: one whole cycle (start-up included).
MODE_CHECK_FRAMES = CYCLE


# ----------------------------------------------------------------------------------------------
# files


def read_safetensors(path):
    """(metadata dict, {name: np.ndarray}) of a safetensors file: with the safetensors numpy API
    when it is installed, else a minimal reader of the same format (8-byte header length, JSON
    header, raw little-endian C-contiguous data)."""
    try:
        from safetensors import safe_open

        with safe_open(str(path), framework="np") as f:
            return dict(f.metadata() or {}), {k: f.get_tensor(k) for k in f.keys()}
    except ImportError:
        pass
    raw = Path(path).read_bytes()
    (n,) = struct.unpack("<Q", raw[:8])
    header = json.loads(raw[8 : 8 + n])
    meta = header.pop("__metadata__", {})
    dtypes = {"F32": np.float32, "I32": np.int32, "F16": np.float16, "I64": np.int64, "F64": np.float64}
    out = {}
    for k, info in header.items():
        if info["dtype"] == "BF16":
            a, b = info["data_offsets"]
            u = np.frombuffer(raw[8 + n + a : 8 + n + b], dtype=np.uint16).astype(np.uint32) << 16
            out[k] = u.view(np.float32).reshape(info["shape"])
            continue
        a, b = info["data_offsets"]
        out[k] = np.frombuffer(raw[8 + n + a : 8 + n + b], dtype=dtypes[info["dtype"]]).reshape(info["shape"]).copy()
    return meta, out


def csr_parts(t, prefix, rows, index_name="indices", value_name="values"):
    indptr = t[prefix + "indptr"].astype(np.int64)
    assert indptr.shape == (rows + 1,)
    row = np.repeat(np.arange(rows), np.diff(indptr))
    return row, t[prefix + index_name].astype(np.int64), t[prefix + value_name].astype(np.float32)


def csr_dense(t, prefix, shape, index_name="indices", value_name="values"):
    row, col, val = csr_parts(t, prefix, shape[0], index_name, value_name)
    m = np.zeros(shape, dtype=np.float64)
    np.add.at(m, (row, col), val)
    return m.astype(np.float32)


def write_demo_files(outdir: Path, latent: str):
    body = outdir / "demo.body.safetensors"
    dyn = outdir / f"{latent}.dsnet.safetensors"
    if not (body.exists() and dyn.exists()):
        cmd = ["cargo", "run", "--release", "--quiet", "--example", "write_demo", "--", str(body), str(dyn), latent]
        subprocess.run(cmd, cwd=REPO, check=True, stdout=subprocess.DEVNULL)
    return body, dyn


# ----------------------------------------------------------------------------------------------
# multiply-adds per frame, from the files' shapes


def count_macs(body_t, dyn_meta, dyn_t):
    """Multiply-adds of one frame, per part, as the model defines the arithmetic (no structure
    exploited: the last ChebConv is counted as a full 6890-vertex convolution)."""
    rows = []
    channels = None
    for part in ("network", "decoder"):
        for i, s in enumerate(json.loads(dyn_meta[part])):
            p = f"{part}.{i}."
            kind = s["type"]
            if kind == "dense":
                rows.append((f"{part} dense {s['in']}->{s['out']}", s["in"] * s["out"], 0))
            elif kind == "lstm":
                h = s["hidden"]
                rows.append((f"{part} LSTM {s['in']}->{h}", 4 * h * (s["in"] + h), 0))
            elif kind == "gru":
                h = s["hidden"]
                rows.append((f"{part} GRU {s['in']}->{h}", 3 * h * (s["in"] + h), 0))
            elif kind == "upsample":
                nnz = dyn_t[p + "indices"].size
                prev_c = channels
                rows.append((f"decoder upsample {s['from']}->{s['to']} (x{prev_c} ch)", 0, nnz * prev_c))
            elif kind == "reshape":
                channels = s["channels"]
                continue
            elif kind == "cheb_conv":
                v, ci, co, k = s["vertices"], s["in"], s["out"], s["order"]
                nnz = dyn_t[p + "laplacian.indices"].size
                rows.append((f"decoder ChebConv {ci}->{co} on {v} (K={k}, nnz {nnz})", k * v * ci * co, (k - 1) * nnz * ci))
                channels = co
            if kind == "dense" and part == "decoder":
                channels = None
    v = body_t["template"].shape[0]
    p = body_t["pose_dirs"].shape[0]
    rows.append((f"pose blend shapes {p}x{3 * v}", p * 3 * v, 0))
    nnz = body_t["skinning.joints"].size
    rows.append((f"sparse LBS ({nnz} influences x 12, + 9 per vertex)", 0, 12 * nnz + 9 * v))
    rows.append(("denormalize (3V)", 3 * v, 0))
    return rows


def upsampled_pairs(dyn_meta, dyn_t):
    """(counted, executed) multiply-adds of the decoder's up-sampling + ChebConv pairs that
    libdsnet evaluates on the coarse side (`ChebConv::upsampled_operator`: dense V_c in out K,
    sparse (K-1) nnz(L) out + K nnz(U) out, taken when fewer than up-sampling first)."""
    stages = json.loads(dyn_meta["decoder"])
    counted = executed = 0
    for i in range(1, len(stages)):
        up, conv = stages[i - 1], stages[i]
        if up["type"] != "upsample" or conv["type"] != "cheb_conv":
            continue
        v, ci, co, k = conv["vertices"], conv["in"], conv["out"], conv["order"]
        nnz_u = dyn_t[f"decoder.{i - 1}.indices"].size
        nnz_l = dyn_t[f"decoder.{i}.laplacian.indices"].size
        side = co if co < ci else ci
        direct = v * ci * co * k + (k - 1) * nnz_l * side + nnz_u * ci
        fused = up["from"] * ci * co * k + (k - 1) * nnz_l * co + k * nnz_u * co
        if co in (16, 32) and ci in (16, 32) and fused < direct:
            counted += k * v * ci * co + (k - 1) * nnz_l * ci + nnz_u * ci
            executed += fused
    return counted, executed


# ----------------------------------------------------------------------------------------------
# motion (the same walk as benches/pipeline.rs)


def walk(num_joints, frames):
    """Poses (every joint swinging, periodic over CYCLE frames) and translations (forward 1.2 m/s,
    vertical bob), frames 1..frames like benches/pipeline.rs's Walk::next."""
    poses, transls = [], []
    i = np.arange(3 * num_joints, dtype=np.float32)
    amp = np.where(i < 3, 0.08, 0.15 + 0.25 * ((i % 7) / 6.0)).astype(np.float32)
    for t in range(1, frames + 1):
        ph = np.float32(2 * np.pi * (t % CYCLE) / CYCLE)
        poses.append((amp * np.sin(ph + 0.9 * i) + 0.05 * np.cos(2 * ph + 0.4 * i)).astype(np.float32))
        transls.append(np.array([0.0, 0.03 * np.sin(2 * ph), 0.02 * (t % 1000)], dtype=np.float32))
    return poses, transls


# ----------------------------------------------------------------------------------------------
# torch model


def build_torch(torch, body_meta, body_t, dyn_meta, dyn_t, num_betas_used):
    nn = torch.nn
    F = torch.nn.functional
    f32 = lambda a: torch.as_tensor(np.ascontiguousarray(a, dtype=np.float32))  # noqa: E731
    i64 = lambda a: torch.as_tensor(np.ascontiguousarray(a, dtype=np.int64))  # noqa: E731

    class Sparse(nn.Module):
        """y = S x for a sparse [rows, cols] S (CSR in the file), x [cols, C]: gather + index_add."""

        def __init__(self, rows, row, col, val):
            super().__init__()
            self.rows = rows
            self.register_buffer("row", i64(row))
            self.register_buffer("col", i64(col))
            self.register_buffer("val", f32(val)[:, None])

        def forward(self, x):
            contrib = x.index_select(0, self.col) * self.val
            return torch.zeros(self.rows, x.shape[1], dtype=x.dtype).index_add(0, self.row, contrib)

    class ChebConv(nn.Module):
        def __init__(self, spec, t, p):
            super().__init__()
            v = spec["vertices"]
            self.L = Sparse(v, *csr_parts(t, p + "laplacian.", v))
            self.k = spec["order"]
            w = t[p + "weight"].astype(np.float32)  # [K, in, out]
            self.register_buffer("w", f32(w.reshape(self.k * spec["in"], spec["out"])))
            self.register_buffer("b", f32(t[p + "bias"]) if spec["bias"] else None)
            self.relu = spec["activation"] == "relu"
            assert spec["activation"] in ("relu", "linear")

        def forward(self, x):
            ts = [x, self.L(x)]
            for _ in range(2, self.k):
                ts.append(2 * self.L(ts[-1]) - ts[-2])
            y = torch.cat(ts[: self.k], dim=1) @ self.w
            if self.b is not None:
                y = y + self.b
            return F.relu(y) if self.relu else y

    def act(name):
        return {"linear": lambda x: x, "relu": F.relu, "tanh": torch.tanh, "sigmoid": torch.sigmoid}[name]

    class Dense(nn.Module):
        def __init__(self, spec, t, p):
            super().__init__()
            self.register_buffer("w", f32(t[p + "weight"].astype(np.float32).T))
            self.register_buffer("b", f32(t[p + "bias"]) if spec["bias"] else None)
            self.act = spec["activation"]

        def forward(self, x):
            y = x @ self.w
            if self.b is not None:
                y = y + self.b
            return act(self.act)(y)

    class Lstm(nn.Module):
        """One LSTM cell step, gate order i, f, g, o (PyTorch's)."""

        def __init__(self, spec, t, p):
            super().__init__()
            self.h = spec["hidden"]
            self.register_buffer("wih", f32(t[p + "weight_ih"].astype(np.float32).T))
            self.register_buffer("whh", f32(t[p + "weight_hh"].astype(np.float32).T))
            self.register_buffer("b", f32(t[p + "bias"]))

        def forward(self, x, h, c):
            g = x @ self.wih + h @ self.whh + self.b
            i, f, gg, o = torch.split(g, self.h, dim=-1)
            c = torch.sigmoid(f) * c + torch.sigmoid(i) * torch.tanh(gg)
            h = torch.sigmoid(o) * torch.tanh(c)
            return h, c

    class BatchNorm(nn.Module):
        def __init__(self, spec, t, p):
            super().__init__()
            scale = t[p + "gamma"] / np.sqrt(t[p + "var"].astype(np.float64) + spec["epsilon"])
            self.register_buffer("scale", f32(scale))
            self.register_buffer("shift", f32(t[p + "beta"] - t[p + "mean"] * scale))

        def forward(self, x):
            return x * self.scale + self.shift

    class Network(nn.Module):
        """The network layers of a dynamics file; states are (h, c) per LSTM, flat tensors."""

        def __init__(self, meta, t):
            super().__init__()
            layers = []
            for i, s in enumerate(json.loads(meta["network"])):
                p = f"network.{i}."
                layers.append({"dense": Dense, "lstm": Lstm, "batch_norm": BatchNorm}[s["type"]](s, t, p))
            self.layers = nn.ModuleList(layers)
            self.hidden = [s["hidden"] for s in json.loads(meta["network"]) if s["type"] == "lstm"]
            has_norm = "input.mean" in t
            self.register_buffer("in_mean", f32(t["input.mean"]) if has_norm else None)
            self.register_buffer("in_std", f32(t["input.std"]) if has_norm else None)

        def forward(self, x, state):
            if self.in_mean is not None:
                x = (x - self.in_mean) / self.in_std
            out_state = []
            j = 0
            for layer in self.layers:
                if isinstance(layer, Lstm):
                    h, c = layer(x, state[2 * j], state[2 * j + 1])
                    out_state += [h, c]
                    x = h
                    j += 1
                else:
                    x = layer(x)
            return x, out_state

    class Decoder(nn.Module):
        def __init__(self, meta, t):
            super().__init__()
            stages = []
            for i, s in enumerate(json.loads(meta["decoder"])):
                p = f"decoder.{i}."
                kind = s["type"]
                if kind == "dense":
                    stages.append(Dense(s, t, p))
                elif kind == "reshape":
                    stages.append(Reshape(s["vertices"], s["channels"]))
                elif kind == "upsample":
                    stages.append(Sparse(s["to"], *csr_parts(t, p, s["to"])))
                elif kind == "cheb_conv":
                    stages.append(ChebConv(s, t, p))
                else:
                    raise ValueError(f"decoder layer {kind} not supported here")
            self.stages = nn.ModuleList(stages)
            self.register_buffer("out_mean", f32(t["output.mean"].reshape(-1, 3)))
            self.register_buffer("out_std", f32(t["output.std"].reshape(-1, 3)))

        def forward(self, z):
            y = z
            for s in self.stages:
                y = s(y)
            return y * self.out_std + self.out_mean  # [V, 3]

    class Reshape(nn.Module):
        def __init__(self, v, c):
            super().__init__()
            self.v, self.c = v, c

        def forward(self, x):
            return x.reshape(self.v, self.c)

    def quat(aa):
        """Unit quaternions [n, 4] (w first) of axis-angles [n, 3]; zero vectors give identity."""
        angle = torch.linalg.vector_norm(aa, dim=-1, keepdim=True)
        safe = torch.where(angle > 0, angle, torch.ones_like(angle))
        vec = torch.where(angle > 0, torch.sin(angle / 2) * aa / safe, torch.zeros_like(aa))
        return torch.cat([torch.cos(angle / 2), vec], dim=-1)

    def research_angular_velocity(p_prev, p_now, count, dt):
        q1 = quat(p_prev.reshape(-1, 3)[:count])
        q2 = quat(p_now.reshape(-1, 3)[:count])
        # dq = q2 * conj(q1)
        w1, v1 = q1[:, :1], -q1[:, 1:]
        w2, v2 = q2[:, :1], q2[:, 1:]
        w = w2 * w1 - (v2 * v1).sum(-1, keepdim=True)
        v = w2 * v1 + w1 * v2 + torch.linalg.cross(v2, v1)
        a = 2 * torch.atan2(torch.linalg.vector_norm(v, dim=-1, keepdim=True), w)
        return (v * a / dt).reshape(-1)

    class Features(nn.Module):
        """The research features of frame n from poses n-2, n-1, n and translations n-1, n."""

        def __init__(self, meta):
            super().__init__()
            self.blocks = json.loads(meta["input"])["blocks"]
            self.dt0 = 1.0 / float(meta["frame_rate"])
            for b in self.blocks:
                assert b["type"] in ("research_angular_velocity", "research_root_terms", "research_angular_acceleration", "pose_axis_angle"), b

        def forward(self, p0, p1, p2, t1, t2):
            out = []
            for b in self.blocks:
                dt = b.get("dt", self.dt0)
                kind = b["type"]
                if kind == "research_angular_velocity":
                    out.append(research_angular_velocity(p1, p2, b["joints"], dt))
                elif kind == "research_root_terms":
                    d = t2 - t1
                    div = b.get("divisor", 60)
                    out.append(torch.cat([d / div, 2 * d / div**2]))
                elif kind == "research_angular_acceleration":
                    w2 = research_angular_velocity(p1, p2, b["joints"], dt)
                    w1 = research_angular_velocity(p0, p1, b["joints"], dt)
                    out.append((w2 - w1) / dt)
                else:  # pose_axis_angle
                    out.append(p2.reshape(-1, 3)[b["joints"]].reshape(-1))
            return torch.cat(out)

    # ---- SMPL, as smplx.lbs computes it (batch of 1) ----
    parents = json.loads(body_meta["parents"])
    v = body_t["template"].shape[0]
    nj = len(parents)

    def batch_rodrigues(rot_vecs):
        n = rot_vecs.shape[0]
        angle = torch.linalg.vector_norm(rot_vecs + 1e-8, dim=1, keepdim=True)
        rot_dir = rot_vecs / angle
        cos = torch.unsqueeze(torch.cos(angle), dim=1)
        sin = torch.unsqueeze(torch.sin(angle), dim=1)
        rx, ry, rz = torch.split(rot_dir, 1, dim=1)
        zeros = torch.zeros((n, 1), dtype=rot_vecs.dtype)
        k = torch.cat([zeros, -rz, ry, rz, zeros, -rx, -ry, rx, zeros], dim=1).view((n, 3, 3))
        ident = torch.eye(3, dtype=rot_vecs.dtype).unsqueeze(dim=0)
        return ident + sin * k + (1 - cos) * torch.bmm(k, k)

    def transform_mat(r, t):
        return torch.cat([F.pad(r, [0, 0, 0, 1]), F.pad(t, [0, 0, 0, 1], value=1)], dim=2)

    class Smpl(nn.Module):
        def __init__(self):
            super().__init__()
            self.register_buffer("v_template", f32(body_t["template"]))
            sd = body_t["shape_dirs"].astype(np.float32)[:num_betas_used]  # [B, 3V]
            self.register_buffer("shapedirs", f32(sd.reshape(-1, v, 3).transpose(1, 2, 0)))  # [V, 3, B]
            self.register_buffer("posedirs", f32(body_t["pose_dirs"].astype(np.float32)))  # [P, 3V]
            self.register_buffer("J_regressor", f32(csr_dense(body_t, "joint_regressor.", (nj, v))))
            self.register_buffer("lbs_weights", f32(csr_dense(body_t, "skinning.", (v, nj), "joints", "weights")))
            self.parents = parents
            self.register_buffer("parents_t", i64(parents[1:]))

        def forward(self, betas, pose, transl, offsets):
            """betas [1, B], pose [1, 3J], transl [1, 3], offsets [V, 3] (rest pose)."""
            v_shaped = self.v_template + torch.einsum("bl,mkl->bmk", betas, self.shapedirs)
            joints = torch.einsum("bik,ji->bjk", v_shaped, self.J_regressor)
            rot_mats = batch_rodrigues(pose.view(-1, 3)).view(1, -1, 3, 3)
            ident = torch.eye(3, dtype=pose.dtype)
            pose_feature = (rot_mats[:, 1:, :, :] - ident).view(1, -1)
            pose_offsets = torch.matmul(pose_feature, self.posedirs).view(1, -1, 3)
            v_posed = pose_offsets + v_shaped + offsets
            # batch_rigid_transform
            jnt = torch.unsqueeze(joints, dim=-1)
            rel_joints = torch.cat([jnt[:, :1], jnt[:, 1:] - jnt[:, self.parents_t]], dim=1)
            transforms_mat = transform_mat(rot_mats.reshape(-1, 3, 3), rel_joints.reshape(-1, 3, 1)).reshape(-1, nj, 4, 4)
            chain = [transforms_mat[:, 0]]
            for i in range(1, nj):
                chain.append(torch.matmul(chain[self.parents[i]], transforms_mat[:, i]))
            transforms = torch.stack(chain, dim=1)
            joints_homogen = F.pad(jnt, [0, 0, 0, 1])
            rel_transforms = transforms - F.pad(torch.matmul(transforms, joints_homogen), [3, 0, 0, 0, 0, 0, 0, 0])
            t = torch.matmul(self.lbs_weights.unsqueeze(0), rel_transforms.view(1, nj, 16)).view(1, -1, 4, 4)
            homogen = torch.ones([1, v_posed.shape[1], 1], dtype=pose.dtype)
            v_posed_homo = torch.cat([v_posed, homogen], dim=2)
            v_homo = torch.matmul(t, torch.unsqueeze(v_posed_homo, dim=-1))
            return v_homo[:, :, :3, 0] + transl.unsqueeze(1)

    class Pipeline(nn.Module):
        """One frame: features -> network (state in, state out) -> decoder -> SMPL."""

        def __init__(self):
            super().__init__()
            self.features = Features(dyn_meta)
            self.network = Network(dyn_meta, dyn_t)
            self.decoder = Decoder(dyn_meta, dyn_t)
            self.smpl = Smpl()

        def forward(self, betas, p0, p1, p2, t1, t2, h0, c0, h1, c1):
            x = self.features(p0, p1, p2, t1, t2)
            z, st = self.network(x, [h0, c0, h1, c1])
            offsets = self.decoder(z)
            verts = self.smpl(betas, p2.unsqueeze(0), t2.unsqueeze(0), offsets)
            return verts, st[0], st[1], st[2], st[3]

    class SmplAlone(nn.Module):
        def __init__(self, smpl):
            super().__init__()
            self.smpl = smpl

        def forward(self, betas, pose, transl):
            return self.smpl(betas, pose, transl, torch.zeros(v, 3))

    pipe = Pipeline().eval()
    return pipe, SmplAlone(pipe.smpl).eval(), Network


# ----------------------------------------------------------------------------------------------
# timing


def stats(ts, frames):
    ts = sorted(ts)
    return {"median_us": statistics.median(ts) / 1e3, "p10_us": ts[len(ts) // 10] / 1e3, "p90_us": ts[(9 * len(ts)) // 10] / 1e3, "frames": frames}


class Plan:
    """Timings to take, run interleaved: the contenders of one comparison (e.g. every `pipeline`
    measurement of libdsnet, PyTorch and ONNX Runtime) take turns in blocks of a few frames, so a
    burst of load from other jobs on a shared machine hits all of them alike, not one."""

    def __init__(self, warmup, block=10):
        self.items, self.warmup, self.block, self.keep = [], warmup, block, []

    def add(self, results, key, fn, frames):
        """`fn(i)` runs frame i (a per-contender counter); the stats go to `results[key]`."""
        self.items.append((results, key, fn, frames))

    def run(self):
        groups = {}
        for it in self.items:
            groups.setdefault(it[1].split("/")[0].split(" ")[0], []).append(it)
        for items in groups.values():
            counters = [0] * len(items)
            samples = [[] for _ in items]
            for n, (_, _, fn, _) in enumerate(items):
                for _ in range(self.warmup):
                    fn(counters[n])
                    counters[n] += 1
            frames = max(it[3] for it in items)
            for _ in range(-(-frames // self.block)):
                for n, (_, _, fn, _) in enumerate(items):
                    for _ in range(self.block):
                        t0 = time.perf_counter_ns()
                        fn(counters[n])
                        samples[n].append(time.perf_counter_ns() - t0)
                        counters[n] += 1
            for (res, key, _, _), ts in zip(items, samples):
                res[key] = stats(ts, len(ts))


def ort_session(ort, path):
    so = ort.SessionOptions()
    so.intra_op_num_threads = 1
    so.inter_op_num_threads = 1
    so.execution_mode = ort.ExecutionMode.ORT_SEQUENTIAL
    so.graph_optimization_level = ort.GraphOptimizationLevel.ORT_ENABLE_ALL
    return ort.InferenceSession(str(path), so, providers=["CPUExecutionProvider"])


def export_onnx(torch, module, args, names, outputs, path):
    """torch.onnx.export of `module` (the dynamo exporter when it works, else the TorchScript one)."""
    errors = []
    for dynamo in (True, False):
        try:
            torch.onnx.export(module, args, str(path), input_names=names, output_names=outputs, dynamo=dynamo, opset_version=18, verbose=False)
            return "dynamo" if dynamo else "torchscript"
        except Exception as e:  # noqa: BLE001 - report and try the other exporter
            errors.append(f"dynamo={dynamo}: {type(e).__name__}: {str(e)[:300]}")
    raise RuntimeError("ONNX export failed: " + " | ".join(errors))


# ----------------------------------------------------------------------------------------------
# main


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--frames", type=int, default=400, help="timed frames per measurement (default 400)")
    ap.add_argument("--warmup", type=int, default=40)
    ap.add_argument("--latent", default="demo", choices=["demo", "demo-z100"])
    ap.add_argument("--demo-dir", default=None, help="directory for the demo files written by examples/write_demo (default: a temp dir)")
    ap.add_argument("--skip-onnx", action="store_true")
    ap.add_argument("--peak", type=float, default=None, help="one core's peak f32 GFLOP/s for the fraction-of-peak columns (default: the criterion fma_peak median of the best level, `cargo bench --bench kernels -- fma_peak`)")
    ap.add_argument("--write-doc", default=None, help="write docs/PERFORMANCE.md here (tables of this run + criterion medians)")
    ap.add_argument("--criterion-dir", default=str(REPO / "target" / "criterion"))
    ap.add_argument("--json", default=None, help="also dump the raw results as JSON here")
    ap.add_argument("--from-json", default=None, help="no timing: render the doc from the peers results of a saved --json file and the criterion results under --criterion-dir (those saved in the file if that directory has none)")
    args = ap.parse_args()

    if args.from_json:
        saved = json.loads(Path(args.from_json).read_text())
        root = Path(args.criterion_dir)
        crit = read_criterion(root) or saved.get("criterion", {})
        peaks = read_fma_peaks(root) or saved.get("fma_peaks", {})
        text = render(saved["peers"], crit, peak_of(args.peak, peaks, saved["peers"]["levels"]))
        print(text)
        if args.write_doc:
            Path(args.write_doc).write_text(text)
            print(f"wrote {args.write_doc}")
        return

    import torch

    torch.set_num_threads(1)
    torch.set_num_interop_threads(1)
    sys.path.insert(0, str(REPO / "bindings" / "python"))
    import dsnet
    from dsnet import _library

    demo_dir = Path(args.demo_dir or tempfile.mkdtemp(prefix="dsnet-peers-"))
    demo_dir.mkdir(parents=True, exist_ok=True)
    body_path, dyn_path = write_demo_files(demo_dir, args.latent)
    body_meta, body_t = read_safetensors(body_path)
    dyn_meta, dyn_t = read_safetensors(dyn_path)
    nj = len(json.loads(body_meta["parents"]))
    nv = body_t["template"].shape[0]

    results = {"latent": args.latent, "frames": args.frames, "libdsnet": {}, "torch": {}, "onnxruntime": {}, "check": {}}
    results["macs"] = count_macs(body_t, dyn_meta, dyn_t)
    results["upsampled_pairs"] = upsampled_pairs(dyn_meta, dyn_t)
    betas = np.zeros(int(body_meta["num_betas"]) + int(body_meta["num_expression"]), dtype=np.float32)
    betas[: len(BETAS)] = BETAS
    pipe, smpl_alone, TorchNetwork = build_torch(torch, body_meta, body_t, dyn_meta, dyn_t, betas.size)
    n_frames = args.frames + args.warmup + 2
    poses, transls = walk(nj, max(n_frames, MODE_CHECK_FRAMES) + 2)
    tp = [torch.from_numpy(p) for p in poses]
    tt = [torch.from_numpy(t) for t in transls]
    tb = torch.from_numpy(betas)[None]
    hidden = 16

    # ---- libdsnet through the C API (ctypes; the binding's handles, no per-frame allocation) ----
    lib = _library.load()
    levels = [lv for lv in ("scalar", "avx2", "avx512") if lv == "scalar" or _isa_available(dsnet, lv, body_path, dyn_path)]
    out = np.empty(nv * 3, dtype=np.float32)
    fptr = ctypes.POINTER(ctypes.c_float)
    out_p = out.ctypes.data_as(fptr)
    pose_p = [p.ctypes.data_as(fptr) for p in poses]
    tr_p = [t.ctypes.data_as(fptr) for t in transls]

    def lib_step(ch):
        h = ch._handle

        def f(i):
            st = lib.dsnet_character_step(h, pose_p[i % n_frames], 3 * nj, tr_p[i % n_frames], out_p, out.size)
            if st != 0:
                raise RuntimeError(f"dsnet_character_step status {st}")

        return f

    plan = Plan(args.warmup)
    models = {}
    for lv in levels:
        m = dsnet.Model(body=body_path, dynamics=dyn_path, isa=lv)
        ch = m.character(betas)
        for i in range(2):
            lib_step(ch)(i)
        models[lv] = (m, ch)
        plan.add(results["libdsnet"], f"pipeline/{lv}", lib_step(ch), args.frames)
        mb = dsnet.Model(body=body_path, isa=lv)
        chb = mb.character(betas)
        plan.add(results["libdsnet"], f"smpl/{lv}", lib_step(chb), args.frames)
        plan.keep += [mb, chb]
    # The public binding's step (allocates the output array, checks, lock): what a Python user sees.
    best = levels[-1]
    m, ch = models[best]
    plan.add(results["libdsnet"], f"pipeline/{best} (dsnet.Character.step)", lambda i: ch.step(poses[i % n_frames], transls[i % n_frames]), args.frames)
    # int8 pose blend shapes and one character on two cores, at the best level, in the same
    # interleaved groups as the f32 rows (so their ratios to the peers are of the same moments).
    for sfx, kw in PEER_MODES.items():
        for key, dyn in (("pipeline", dyn_path), ("smpl", None)):
            mm = dsnet.Model(body=body_path, dynamics=dyn, isa=best, **kw)
            check_mode_applied(mm, kw)
            chm = mm.character(betas)
            for i in range(2):
                lib_step(chm)(i)
            plan.add(results["libdsnet"], f"{key}/{best}-{sfx}", lib_step(chm), args.frames)
            plan.keep += [mm, chm]

    # ---- check: torch vertices == libdsnet vertices over the first frames of the walk ----
    check = dsnet.Model(body=body_path, dynamics=dyn_path, isa=best).character(betas)
    zero_h = torch.zeros(hidden)
    state = [zero_h, zero_h, zero_h, zero_h]
    worst, worst_smpl = 0.0, 0.0
    with torch.inference_mode():
        for n in range(12):
            ref = check.step(poses[n], transls[n])
            if n < 2:  # research start-up: plain SMPL
                got = smpl_alone(tb, tp[n][None], tt[n][None])[0].numpy()
                worst_smpl = max(worst_smpl, float(np.abs(got - ref).max()))
            else:
                got, *state = pipe(tb, tp[n - 2], tp[n - 1], tp[n], tt[n - 1], tt[n], *state)
                worst = max(worst, float(np.abs(got[0].numpy() - ref).max()))
        off = check.dynamic_offsets
    results["check"] = {"frames": 12, "max_vertex_diff_m": worst, "max_vertex_diff_startup_m": worst_smpl, "max_dynamic_offset_m": float(np.abs(off).max())}
    print(f"check torch vs libdsnet: max |vertex diff| {worst:.3g} m over frames 2..11 (offsets up to {np.abs(off).max():.3g} m), start-up frames {worst_smpl:.3g} m")
    if worst > 1e-4 or worst_smpl > 1e-4:
        raise SystemExit("torch model does not compute what libdsnet computes (tolerance 1e-4 m)")
    results["check"]["modes"] = check_modes(dsnet, body_path, dyn_path, best, betas, poses, transls, MODE_CHECK_FRAMES)

    # ---- torch eager ----
    def torch_step(i):
        nonlocal state
        j = i % (n_frames - 2) + 2
        _, *state = pipe(tb, tp[j - 2], tp[j - 1], tp[j], tt[j - 1], tt[j], *state)

    plan.add(results["torch"], "pipeline", torch_step, args.frames)
    plan.add(results["torch"], "smpl", lambda i: smpl_alone(tb, tp[i % n_frames][None], tt[i % n_frames][None]), args.frames)

    # ---- slides' network (raw input 82 -> 100) ----
    slides_path = REPO / "tests" / "fixtures" / "keras_small.dsnet.safetensors"
    s_meta, s_t = read_safetensors(slides_path)
    snet = TorchNetwork(s_meta, s_t).eval()
    s_hidden = snet.hidden
    xs = [np.sin(np.arange(82, dtype=np.float32) * 0.37 + k * 0.11).astype(np.float32) for k in range(64)]
    txs = [torch.from_numpy(x) for x in xs]
    s_state = [torch.zeros(h) for h in s_hidden for _ in range(2)]
    net = dsnet.Network(slides_path, isa=best)
    ref_y = [net.step(x) for x in xs[:5]]
    with torch.inference_mode():
        st = s_state
        got = []
        for x in txs[:5]:
            y, st = snet(x, st)
            got.append(y.numpy())
    results["check"]["slides_max_diff"] = float(max(np.abs(a - b).max() for a, b in zip(got, ref_y)))
    net.reset()
    ys = np.empty(100, dtype=np.float32)
    ys_p = ys.ctypes.data_as(fptr)
    xs_p = [x.ctypes.data_as(fptr) for x in xs]
    for lv in levels:
        nl = dsnet.Network(slides_path, isa=lv)

        def nstep(i, h=nl._handle):
            if lib.dsnet_network_step(h, xs_p[i % 64], 82, ys_p, 100) != 0:
                raise RuntimeError("dsnet_network_step failed")

        plan.add(results["libdsnet"], f"slides_network/{lv}", nstep, args.frames * 5)
        plan.keep.append(nl)

    def snet_step(i):
        nonlocal s_state
        _, s_state = snet(txs[i % 64], s_state)

    plan.add(results["torch"], "slides_network", snet_step, args.frames * 5)

    # ---- ONNX Runtime: the same modules exported ----
    if not args.skip_onnx:
        import onnxruntime as ort

        results["onnxruntime"]["version"] = ort.__version__
        with tempfile.TemporaryDirectory() as tmp:
            tmp = Path(tmp)
            names = ["betas", "p0", "p1", "p2", "t1", "t2", "h0", "c0", "h1", "c1"]
            outs = ["vertices", "h0o", "c0o", "h1o", "c1o"]
            # Distinct state tensors: torch.export merges aliased inputs into one graph input.
            ex_args = (tb, tp[0], tp[1], tp[2], tt[1], tt[2], *[torch.zeros(hidden) for _ in range(4)])
            results["onnxruntime"]["exporter"] = export_onnx(torch, pipe, ex_args, names, outs, tmp / "pipeline.onnx")
            sess = ort_session(ort, tmp / "pipeline.onnx")
            feed_names = [i.name for i in sess.get_inputs()]
            zh = np.zeros(hidden, dtype=np.float32)
            o_state = [zh, zh, zh, zh]
            # the same check as for torch
            ref_check = dsnet.Model(body=body_path, dynamics=dyn_path, isa=best).character(betas)
            worst_o = 0.0
            for n in range(12):
                ref = ref_check.step(poses[n], transls[n])
                if n >= 2:
                    feed = dict(zip(feed_names, [betas[None], poses[n - 2], poses[n - 1], poses[n], transls[n - 1], transls[n], *o_state]))
                    v, *o_state = sess.run(None, feed)
                    worst_o = max(worst_o, float(np.abs(v[0] - ref).max()))
            results["check"]["onnx_max_vertex_diff_m"] = worst_o
            print(f"check onnxruntime vs libdsnet: max |vertex diff| {worst_o:.3g} m")
            if worst_o > 1e-4:
                raise SystemExit("ONNX model does not compute what libdsnet computes (tolerance 1e-4 m)")

            def ort_step(i):
                nonlocal o_state
                j = i % (n_frames - 2) + 2
                feed = dict(zip(feed_names, [betas[None], poses[j - 2], poses[j - 1], poses[j], transls[j - 1], transls[j], *o_state]))
                _, *o_state = sess.run(None, feed)

            plan.add(results["onnxruntime"], "pipeline", ort_step, args.frames)

            export_onnx(torch, smpl_alone, (tb, tp[0][None], tt[0][None]), ["betas", "pose", "transl"], ["vertices"], tmp / "smpl.onnx")
            s_sess = ort_session(ort, tmp / "smpl.onnx")
            s_names = [i.name for i in s_sess.get_inputs()]
            plan.add(results["onnxruntime"], "smpl", lambda i: s_sess.run(None, dict(zip(s_names, [betas[None], poses[i % n_frames][None], transls[i % n_frames][None]]))), args.frames)

            class SlidesStep(torch.nn.Module):
                def __init__(self, net):
                    super().__init__()
                    self.net = net

                def forward(self, x, h, c):
                    y, st = self.net(x, [h, c])
                    return y, st[0], st[1]

            h128, c128 = torch.zeros(s_hidden[0]), torch.zeros(s_hidden[0])
            export_onnx(torch, SlidesStep(snet).eval(), (txs[0], h128, c128), ["x", "h", "c"], ["y", "ho", "co"], tmp / "slides.onnx")
            n_sess = ort_session(ort, tmp / "slides.onnx")
            n_names = [i.name for i in n_sess.get_inputs()]
            z128 = np.zeros(s_hidden[0], dtype=np.float32)
            n_state = [z128, z128]
            got = []
            for x in xs[:5]:
                y, *n_state = n_sess.run(None, dict(zip(n_names, [x, *n_state])))
                got.append(y)
            results["check"]["onnx_slides_max_diff"] = float(max(np.abs(a - b).max() for a, b in zip(got, ref_y)))
            n_state = [z128, z128]

            def ort_nstep(i):
                nonlocal n_state
                _, *n_state = n_sess.run(None, dict(zip(n_names, [xs[i % 64], *n_state])))

            plan.add(results["onnxruntime"], "slides_network", ort_nstep, args.frames * 5)

    load_before = machine_info()["load"]
    print("timing (interleaved) ...", flush=True)
    with torch.inference_mode():
        plan.run()
    results["torch"]["version"] = torch.__version__
    results["machine"] = machine_info()
    results["machine"]["load_before"] = load_before
    results["date"] = datetime.datetime.now(datetime.timezone.utc).strftime("%Y-%m-%d %H:%M UTC")
    results["git"] = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=REPO, capture_output=True, text=True).stdout.strip()
    results["levels"] = levels
    crit = read_criterion(Path(args.criterion_dir))
    peaks = read_fma_peaks(Path(args.criterion_dir))
    text = render(results, crit, peak_of(args.peak, peaks, levels))
    print(text)
    if args.json:
        Path(args.json).write_text(json.dumps({"peers": results, "criterion": crit, "fma_peaks": peaks}, indent=1))
    if args.write_doc:
        Path(args.write_doc).write_text(text)
        print(f"wrote {args.write_doc}")


def check_mode_applied(model, kw):
    """Stops unless `model` was loaded in the mode `kw` asks for (PEER_MODES): int8 pose blend
    shapes held as int8, two threads with the parallel frame on, so no row times f32 or one
    thread under another name."""
    p = model.params
    want_pbs = kw.get("pose_blend_shapes")
    if want_pbs is not None and model.pose_blend_shapes_storage != want_pbs:
        raise SystemExit(f"asked for {want_pbs} pose blend shapes, the model holds {model.pose_blend_shapes_storage}")
    if kw.get("parallel_step") and not (model.threads == kw["threads"] and p["parallel_step"]):
        raise SystemExit(f"asked for a parallel frame on {kw['threads']} threads, the model has {model.threads} threads, parallel_step {p['parallel_step']}")


def mode_reference(sfx):
    """The one-thread mode a two-core mode must equal bit for bit ('int8pbs-2t' -> 'int8pbs',
    '2t' -> '' = f32); None for a one-thread mode."""
    if sfx == "2t":
        return ""
    return sfx[: -len("-2t")] if sfx.endswith("-2t") else None


def check_modes(dsnet, body_path, dyn_path, best, betas, poses, transls, frames):
    """Posed vertices of every PEER_MODES model (full pipeline and SMPL alone, level `best`) over
    the first `frames` frames of the walk against the one-thread models: int8 pose blend shapes
    within INT8_TOLERANCE_M of f32, two cores bit for bit equal to one thread of the same storage.
    Stops the script otherwise; returns the measured differences."""
    out = {"frames": frames, "int8_tolerance_m": INT8_TOLERANCE_M}
    for key, dyn in (("pipeline", dyn_path), ("smpl", None)):
        got = {}
        for sfx, kw in (("", {}), *PEER_MODES.items()):
            with dsnet.Model(body=body_path, dynamics=dyn, isa=best, **kw) as m:
                check_mode_applied(m, kw)
                with m.character(betas) as ch:
                    got[sfx] = np.stack([ch.step(poses[n], transls[n]) for n in range(frames)])
        res = {}
        for sfx in PEER_MODES:
            ref = mode_reference(sfx)
            if ref is None:
                diff = float(np.abs(got[sfx] - got[""]).max())
                res[f"{sfx}_max_diff_to_f32_m"] = diff
                print(f"check libdsnet {key} {best}-{sfx} vs f32: max |vertex diff| {diff:.3g} m over {frames} frames (tolerance {INT8_TOLERANCE_M:g} m)")
                if "int8" in sfx and not diff <= INT8_TOLERANCE_M:
                    raise SystemExit(f"{key} with {sfx}: vertices differ from f32 by {diff:.3g} m, more than the {INT8_TOLERANCE_M:g} m of docs/KERNELS.md")
            else:
                a, b = got[sfx], got[ref]
                same = a.shape == b.shape and bool(np.array_equal(a.view(np.uint32), b.view(np.uint32)))
                res[f"{sfx}_bit_identical"] = same
                n_diff = int(np.count_nonzero(a.view(np.uint32) != b.view(np.uint32))) if a.shape == b.shape else a.size
                print(f"check libdsnet {key} {best}-{sfx} vs {best}{'-' + ref if ref else ''}: {'bit-identical' if same else f'{n_diff} values differ'} over {frames} frames")
                if not same:
                    raise SystemExit(f"{key} with {sfx}: the two-core frame is not bit-identical to one thread ({n_diff} of {a.size} vertex coordinates differ, largest {float(np.abs(a - b).max()):.3g} m)")
        out[key] = res
    return out


def _isa_available(dsnet, lv, body_path, dyn_path):
    try:
        dsnet.Model(body=body_path, isa=lv).close()
        return True
    except dsnet.Error:
        return False


def machine_info():
    try:
        lscpu = subprocess.run(["lscpu"], capture_output=True, text=True).stdout
    except OSError:
        lscpu = ""
    keep = ("Architecture", "Model name", "CPU(s):", "Thread(s) per core", "Core(s) per socket", "BogoMIPS", "L1d", "L2", "L3", "Hypervisor")
    lines = [ln.strip() for ln in lscpu.splitlines() if ln.strip().startswith(keep)]
    try:
        load = os.getloadavg()
    except OSError:
        load = (float("nan"),) * 3
    return {"lscpu": lines, "python": platform.python_version(), "load": load}


def read_criterion(root: Path):
    """{group/function/value: median ns} of every criterion benchmark under `root`."""
    out = {}
    if not root.is_dir():
        return out
    for est in sorted(root.glob("**/new/estimates.json")):
        rel = est.parent.parent.relative_to(root).as_posix()
        try:
            out[rel] = json.loads(est.read_text())["median"]["point_estimate"]
        except (KeyError, ValueError):
            continue
    return out


def read_fma_peaks(root: Path):
    """{level: GFLOP/s} of the criterion FMA-peak loops (benches/kernels.rs `fma_peak/<level>_flop`:
    the FLOP per iteration is the benchmark's declared throughput)."""
    out = {}
    for bench in sorted(root.glob("fma_peak/*_flop/new/benchmark.json")):
        try:
            flop = json.loads(bench.read_text())["throughput"]["Elements"]
            ns = json.loads((bench.parent / "estimates.json").read_text())["median"]["point_estimate"]
        except (KeyError, ValueError, TypeError, OSError):
            continue
        out[bench.parent.parent.name.removesuffix("_flop")] = flop / ns
    return out


def peak_of(given, peaks, levels):
    """(GFLOP/s, where it comes from) for the fraction-of-peak tables, or None: `--peak` if given,
    else the measured FMA peak of the widest level that has one."""
    if given:
        return given, "given with `--peak`"
    for lv in reversed(levels):
        if lv in peaks:
            return peaks[lv], f"measured here (criterion `fma_peak/{lv}_flop`: independent FMA chains, benches/kernels.rs)"
    return None


# ----------------------------------------------------------------------------------------------
# the document


def fmt_us(us):
    if us is None:
        return "—"
    return f"{us / 1000:.2f} ms" if us >= 1000 else f"{us:.1f} µs" if us < 100 else f"{us:.0f} µs"


LEVEL_ORDER = {"scalar": 0, "avx2": 1, "avx512": 2, "neon": 3}

# Precision suffixes of the criterion ids (benches/pipeline.rs PRECISIONS, benches/network.rs
# DENSE_STORAGES, benches/batch.rs PRECISIONS) and what they mean, in column order.
PRECISION_NAMES = {
    "f16pbs": "f16 pose blend shapes",
    "bf16pbs": "bf16 pose blend shapes",
    "int8pbs": "int8 pose blend shapes",
    "bf16dec": "bf16 decoder compute",
    "f16pbs-bf16dec": "f16 pose blend shapes + bf16 decoder compute",
    "bf16pbs-bf16dec": "bf16 pose blend shapes + bf16 decoder compute",
    "f16dense": "f16 dense weights",
    "bf16dense": "bf16 dense weights",
    "2t": "two cores (parallel_step)",
    "f16pbs-2t": "f16 pose blend shapes, two cores",
    "int8pbs-2t": "int8 pose blend shapes, two cores",
}


def crit_rows():
    """(row name, criterion id without the variant) of the per-stage tables, in order."""
    groups = [("demo_z8", "demo model, latent 8"), ("demo_z100", "demo model, latent 100")]
    stages = [("features", "features (204)"), ("network_step", "network step (LSTM x2 + dense)"), ("decoder", "decoder (+ denormalize)"), ("body_with_offsets", "body with offsets (SMPL)"), ("step", "**full step**")]
    rows = [(f"{gname}: {sname}", f"{g}/{s}") for g, gname in groups for s, sname in stages]
    return rows + [("SMPL alone: step", "smpl/step"), ("slides' network: step", "slides_network/step")]


def split_label(label):
    """'avx512-f16pbs-bf16dec' -> ('avx512', 'f16pbs-bf16dec'); 'avx2' -> ('avx2', '')."""
    level, _, suffix = label.partition("-")
    return level, suffix


def render_precision(add, crit, labels):
    """The reduced-precision table: the best level's f32 column, then one column per mode."""
    modes = sorted({split_label(lb) for lb in labels if "-" in lb}, key=lambda ls: (list(PRECISION_NAMES).index(ls[1]) if ls[1] in PRECISION_NAMES else 99, ls[1]))
    add("## Reduced precision (criterion, same benches, best kernel level)")
    add("")
    if not modes:
        add("(no reduced-precision results under target/criterion)")
        add("")
        return
    level = max((lv for lv, _ in modes), key=lambda lv: LEVEL_ORDER.get(lv, -1))
    modes = [(lv, sfx) for lv, sfx in modes if lv == level]
    add(f"One character, {level}, one thread except the *two cores* modes. Each mode is benchmarked only for")
    add("the stages whose work it changes (— elsewhere: those stages are the f32 ones); the ratio is the")
    add("one-thread f32 time / mode time. The modes are chosen at load (`ModelParams::pose_blend_shapes`,")
    add("`dense_weights`, `decoder_compute`; the C params and Python keywords of the same names), and each")
    add("bench checks at load that the mode was applied. Their vertex error against f32 is measured and")
    add("bounded by `tests/dynamics/precision.rs` and `tests/kernels/kernels_int8.rs`; the bounds are listed")
    add("in docs/KERNELS.md, *Reduced precision* and *int8 pose blend shapes*. The *two cores* modes")
    add("(`threads = 2`, `parallel_step`: one character's frame split over the calling thread and one")
    add("worker) are bit-identical to one thread of the same storage (`tests/dynamics/parallel_step.rs`).")
    add("")
    add(f"| benchmark | f32 | " + " | ".join(PRECISION_NAMES.get(sfx, sfx) for _, sfx in modes) + " |")
    add("|---|---|" + "---|" * len(modes))
    for name, key in crit_rows():
        base = crit.get(f"{key}/{level}")
        cells = []
        for lv, sfx in modes:
            v = crit.get(f"{key}/{lv}-{sfx}")
            cells.append("—" if v is None else fmt_us(v / 1e3) + (f" ({base / v:.2f}x)" if base else ""))
        if any(c != "—" for c in cells):
            add(f"| {name} | {fmt_us(base / 1e3) if base else '—'} | " + " | ".join(cells) + " |")
    add("")
    add(f"Criterion ids: `group/stage/{level}-suffix`, suffixes " + ", ".join(f"`{sfx}` = {PRECISION_NAMES.get(sfx, sfx)}" for _, sfx in modes) + ".")
    add("")


def batch_results(crit):
    """[(characters, threads, variant label, median ns per batch step)] of benches/batch.rs."""
    out = []
    for k, ns in crit.items():
        parts = k.split("/")
        if len(parts) != 3 or parts[0] != "batch_demo_z8":
            continue
        size, _, threads = parts[1].partition("_")
        try:
            out.append((int(size.lstrip("b")), int(threads.lstrip("t")), parts[2], ns))
        except ValueError:
            continue
    return sorted(out, key=lambda r: (LEVEL_ORDER.get(split_label(r[2])[0], 9), list(PRECISION_NAMES).index(split_label(r[2])[1]) if split_label(r[2])[1] in PRECISION_NAMES else (-1 if not split_label(r[2])[1] else 99), r[0], r[1]))


def best_batch_at_60fps(crit, threads=2):
    """(characters at 60 fps, row) of the f32 batch row with the most characters on `threads`."""
    rows = [r for r in batch_results(crit) if r[1] == threads and not split_label(r[2])[1]]
    if not rows:
        return None, None
    r = max(rows, key=lambda r: r[0] / r[3])
    return r[0] / (r[3] * 1e-9) / 60.0, r


def render_batch(add, crit):
    """The batch table: batch size x threads -> time per step, per character, characters at 60 fps."""
    rows = batch_results(crit)
    add("## Batches (criterion, `cargo bench --bench batch`)")
    add("")
    if not rows:
        add("(no batch results under target/criterion: run `cargo bench --bench batch`)")
        add("")
        return
    add("The demo model (latent 8, full size) stepped as one `Batch::step` over 8 or 64 characters, each")
    add("with its own betas and its own phase of the walk (so every character's features, network state")
    add("and pose blend shape inputs differ), on 1 or 2 threads (`ModelParams::threads`: the calling")
    add("thread plus persistent workers; results are bit-identical on any thread count). *Per character*")
    add("= step time / characters (wall time); *at 60 fps* = characters one such step rate sustains in a")
    add("16.7 ms frame, i.e. the crowd this many cores animate in real time. *vs single* = the one-character")
    add("step (`demo_z8/step`, same level and precision, one thread) / the per-character time.")
    add("")
    add("| characters | threads | variant | ms per step | ms per character | characters/s | characters at 60 fps | vs single |")
    add("|---|---|---|---|---|---|---|---|")
    for n, t, label, ns in rows:
        per = ns / n
        single = crit.get(f"demo_z8/step/{label}")
        vs = f"{single / per:.2f}x" if single else "—"
        lv, sfx = split_label(label)
        name = lv + (f", {PRECISION_NAMES.get(sfx, sfx)}" if sfx else ", f32")
        add(f"| {n} | {t} | {name} | {ns / 1e6:.2f} | {per / 1e6:.3f} | {n / (ns * 1e-9):,.0f} | {n / (ns * 1e-9) / 60:.1f} | {vs} |")
    add("")
    add("Criterion ids: `batch_demo_z8/b{characters}_t{threads}/{level}{-precision}` (throughput = the")
    add("batch size, so criterion also prints characters per second). Flat sampling, 10 samples, 5 s.")
    add("")


def fast_goal(crit, best):
    """Goal row: the full pipeline in the fastest reduced-precision mode measured (16-bit pose
    blend shapes, with the bf16 decoder compute or the f32 decoder, whichever is faster)."""
    name = "full pipeline, 16-bit pose blend shapes (+ bf16 decoder)"
    got = [(crit[f"demo_z8/step/{best}-{sfx}"], sfx) for sfx in ("f16pbs-bf16dec", "bf16pbs-bf16dec", "f16pbs", "bf16pbs")
           if f"demo_z8/step/{best}-{sfx}" in crit]
    if not got:
        return (name, "<= 0.6 ms", "—", "—")
    ns, sfx = min(got)
    what = "with the bf16 decoder" if sfx.endswith("bf16dec") else "with the f32 decoder (faster than the bf16 mode here)"
    return (name, "<= 0.6 ms", f"{fmt_us(ns / 1e3)} {what}", f"criterion demo_z8/step/{best}-{sfx}")


def smpl16_goal(crit, best):
    """Goal row: SMPL alone with 16-bit pose blend shapes (the faster of f16 and bf16)."""
    got = [(crit[f"smpl/step/{best}-{sfx}"], sfx) for sfx in ("f16pbs", "bf16pbs") if f"smpl/step/{best}-{sfx}" in crit]
    if not got:
        return ("SMPL alone, 16-bit pose blend shapes", "<= 0.2 ms", "—", "—")
    ns, sfx = min(got)
    return ("SMPL alone, 16-bit pose blend shapes", "<= 0.2 ms", fmt_us(ns / 1e3) + f" ({sfx[:-3]})", f"criterion smpl/step/{best}-{sfx}")


def batch_goal(crit):
    """Goal row: characters at 60 fps on 2 cores, f32 (the best batch row)."""
    fps, row = best_batch_at_60fps(crit, threads=2)
    if row is None:
        return ("batch on 2 cores, f32", ">= 50 characters at 60 fps", "— (run `cargo bench --bench batch`)", "—")
    n, t, label, ns = row
    return ("batch on 2 cores, f32", ">= 50 characters at 60 fps", f"{fps:.1f} (batch of {n}: {ns / 1e6:.1f} ms per step)", f"criterion batch_demo_z8/b{n}_t{t}/{label}")


def mode_name(sfx):
    """Display name of a PEER_MODES suffix ('' = the f32 one-thread row)."""
    return "f32" if not sfx else PRECISION_NAMES.get(sfx, sfx)


def render_modes(add, r, best):
    """The peers table of libdsnet's int8 and two-core modes (PEER_MODES), timed in the same
    interleaved groups as the f32 rows; nothing for a saved run without them."""
    lib, tor, onx = r["libdsnet"], r["torch"], r["onnxruntime"]
    if not any(isinstance(lib.get(f"{key}/{best}-{sfx}"), dict) for key in ("pipeline", "smpl") for sfx in PEER_MODES):
        return
    add(f"### libdsnet's int8 and two-core modes against the same peers ({best}, same run)")
    add("")
    add("int8 pose blend shapes (`pose_blend_shapes=\"int8\"`, C `DSNET_WEIGHT_STORAGE_INT8`) and one")
    add("character's frame on the machine's two cores (`threads=2, parallel_step=True`: the calling")
    add("thread and one worker), timed in the same interleaved turns as the rows above. The peers run on")
    add("one thread in every row, so the two-core ratios compare two cores with one.")
    cm = r["check"].get("modes")
    if cm:
        tol = cm.get("int8_tolerance_m", INT8_TOLERANCE_M)
        pi = cm.get("pipeline", {}).get("int8pbs_max_diff_to_f32_m")
        si = cm.get("smpl", {}).get("int8pbs_max_diff_to_f32_m")
        same = all(v for d in (cm.get("pipeline", {}), cm.get("smpl", {})) for k, v in d.items() if k.endswith("_bit_identical"))
        add(f"Checked before timing over the first {cm['frames']} frames of the walk (start-up included): with int8 pose")
        add(f"blend shapes the vertices differ from f32 by at most {pi:.2g} m (full pipeline) and {si:.2g} m (SMPL alone),")
        add(f"within the {tol * 1e6:.0f} µm of docs/KERNELS.md; the two-core frames are "
            + ("bit-identical to one thread (f32 and int8, asserted)." if same else "NOT bit-identical to one thread."))
    add("")
    add(f"| one frame | libdsnet threads | libdsnet {best} | p10 | one-thread f32 / this | PyTorch / libdsnet | ORT / libdsnet |")
    add("|---|---|---|---|---|---|---|")
    for key, what in (("pipeline", "full pipeline"), ("smpl", "SMPL alone")):
        base = lib.get(f"{key}/{best}")
        for sfx in ("", *PEER_MODES):
            v = lib.get(f"{key}/{best}" + (f"-{sfx}" if sfx else ""))
            if not isinstance(v, dict):
                continue
            med = v["median_us"]
            vs_f32 = f"{base['median_us'] / med:.2f}x" if isinstance(base, dict) else "—"
            pt = f"{tor[key]['median_us'] / med:.1f}x" if isinstance(tor.get(key), dict) else "—"
            po = f"{onx[key]['median_us'] / med:.1f}x" if isinstance(onx.get(key), dict) else "—"
            threads = "2" if mode_reference(sfx) is not None else "1"
            add(f"| {what}, {mode_name(sfx)} | {threads} | {fmt_us(med)} | {fmt_us(v['p10_us'])} | {vs_f32} | {pt} | {po} |")
    add("")


def issue14_goals(r, crit, best):
    """Rows (goal, target, measured, met, source) of issue 14's goals: criterion medians for the
    times, this run's peers for the ratios (one thread on both sides)."""
    lib, tor, onx = r["libdsnet"], r["torch"], r["onnxruntime"]
    rows = []
    for name, limit_ms, key in (
        ("SMPL alone, int8 pose blend shapes", 0.2, f"smpl/step/{best}-int8pbs"),
        ("full step, int8 pose blend shapes + f32 decoder", 0.65, f"demo_z8/step/{best}-int8pbs"),
        ("decoder alone (f32)", 0.25, f"demo_z8/decoder/{best}"),
        ("one character on 2 cores, f32", 0.5, f"demo_z8/step/{best}-2t"),
        ("one character on 2 cores, int8 pose blend shapes", 0.35, f"demo_z8/step/{best}-int8pbs-2t"),
    ):
        ns = crit.get(key)
        met = "—" if ns is None else ("yes" if ns / 1e6 <= limit_ms else "no")
        rows.append((name, f"<= {limit_ms:g} ms", "— (run `cargo bench --bench pipeline`)" if ns is None else fmt_us(ns / 1e3), met, f"criterion {key}"))
    for mode, floor in (("", 20), ("int8pbs", 25)):
        k = f"pipeline/{best}" + (f"-{mode}" if mode else "")
        v = lib.get(k)
        for peer, d in (("PyTorch eager", tor), ("ONNX Runtime", onx)):
            name = f"vs {peer}, {'f32' if not mode else 'int8 pose blend shapes'}, one thread"
            p = d.get("pipeline")
            if not (isinstance(v, dict) and isinstance(p, dict)):
                rows.append((name, f">= {floor}x faster", "—", "—", f"peers {k}"))
                continue
            x = p["median_us"] / v["median_us"]
            rows.append((name, f">= {floor}x faster", f"{x:.1f}x ({fmt_us(p['median_us'])} / {fmt_us(v['median_us'])})", "yes" if x >= floor else "no", f"peers {k}"))
    return rows


def render(r, crit, peak):
    total_macs = sum(m for _, m, _ in r["macs"]) + sum(s for _, _, s in r["macs"])
    dense_macs = sum(m for _, m, _ in r["macs"])
    levels = r["levels"]
    L = []
    add = L.append
    add("# Performance")
    add("")
    add("<!-- Generated by benches/peers/run_peers.py --write-doc docs/PERFORMANCE.md; do not edit by hand:")
    add("     regenerate with `benches/peers/regenerate.sh` (see the end of this file). -->")
    add("")
    add(f"Measured {r['date']} at commit `{r['git']}` on the machine described under *Machine*: one character")
    add("on **one thread** in f32 unless a section says otherwise (reduced precision and batches on 1-2")
    add("threads have their own sections). All numbers are **medians**; the box is a noisy shared VM with 2")
    add("cores, so expect 10-30 % run-to-run spread (p10/p90 are in the peers table).")
    add("")
    add("## libdsnet against its peers (one run of `benches/peers/run_peers.py`)")
    add("")
    add(f"The same model in all three: the demo architecture at full size (`{r['latent']}`: research")
    add("features 204 -> LSTM 204->16 x2 -> dense 16->z -> CoMA decoder on 27/108/431/1723/6890")
    add("vertices -> SMPL on the 6890-vertex demo body), with libdsnet's demo weights read from the files")
    add("`examples/write_demo` writes. PyTorch eager runs an smplx-style SMPL; the ONNX model is the same")
    add("torch module exported with `torch.onnx` (sparse operators as gather + index_add). Before timing,")
    c = r["check"]
    add(f"the torch model's vertices were checked against libdsnet's: max difference {c['max_vertex_diff_m']:.2g} m over")
    add(f"frames 2-11 (dynamic offsets up to {c['max_dynamic_offset_m']:.2g} m), {c['max_vertex_diff_startup_m']:.2g} m in the start-up frames" + (f", ONNX Runtime {c['onnx_max_vertex_diff_m']:.2g} m" if "onnx_max_vertex_diff_m" in c else "") + ";")
    add(f"slides' network outputs {c['slides_max_diff']:.2g}.")
    add("libdsnet is timed through its C API from the same Python process (ctypes, preallocated")
    add("buffers: the call overhead, ~1 µs, is included).")
    add("")
    lib, tor, onx = r["libdsnet"], r["torch"], r["onnxruntime"]
    best = levels[-1]

    def cell(d, k):
        v = d.get(k)
        return fmt_us(v["median_us"]) if isinstance(v, dict) else "—"

    def ratio(d, k, ref):
        v = d.get(k)
        return f"{v['median_us'] / ref:.1f}x" if isinstance(v, dict) else "—"

    # Columns: the best level, then the other levels this run timed, best first (a level appears once).
    lib_cols = [best] + [lv for lv in reversed(levels) if lv != best]
    add("| one frame, one thread | " + " | ".join(f"libdsnet {lv}" for lv in lib_cols) + f" | PyTorch {tor.get('version', '')} eager | ONNX Runtime {onx.get('version', '')} | PyTorch / libdsnet | ORT / libdsnet |")
    add("|---|" + "---|" * (len(lib_cols) + 4))
    for key, name in (("pipeline", "full pipeline (features + network + decoder + SMPL)"), ("smpl", "SMPL alone (no dynamics)"), ("slides_network", "slides' network step (82 -> 100)")):
        ref = lib.get(f"{key}/{best}", {}).get("median_us")
        add(f"| {name} | " + " | ".join(cell(lib, f"{key}/{lv}") for lv in lib_cols) + f" | {cell(tor, key)} | {cell(onx, key)} | {ratio(tor, key, ref) if ref else '—'} | {ratio(onx, key, ref) if ref else '—'} |")
    add("")
    k = f"pipeline/{best} (dsnet.Character.step)"
    if k in lib:
        add(f"Through the public Python binding (`dsnet.Character.step`, which allocates its output array): {cell(lib, k)} per frame.")
        add("")
    render_modes(add, r, best)
    add("p10 / median / p90 (µs) of each peers measurement:")
    add("")
    add("| measurement | frames | p10 | median | p90 |")
    add("|---|---|---|---|---|")
    for who, d in (("libdsnet", lib), ("PyTorch", tor), ("ONNX Runtime", onx)):
        for key, v in d.items():
            if isinstance(v, dict):
                add(f"| {who} {key} | {v['frames']} | {v['p10_us']:.1f} | {v['median_us']:.1f} | {v['p90_us']:.1f} |")
    add("")

    # ---- criterion ----
    add("## libdsnet per stage (criterion, `cargo bench --bench pipeline --bench network`)")
    add("")
    add("One character, one thread, f32, every kernel level the CPU has.")
    add("")
    if not crit:
        add("(no criterion results found under target/criterion: run the benches first)")
    else:
        # Columns: the plain kernel levels (f32) the pipeline/network benches recorded, in Isa
        # order; the reduced-precision variants (labels `level-suffix`) get their own table.
        ours = [k for k in crit if k.split("/")[0] in ("demo_z8", "demo_z100", "smpl", "slides_network")]
        labels = {k.split("/", 2)[2] for k in ours if k.count("/") == 2}
        crit_levels = sorted((lb for lb in labels if "-" not in lb), key=lambda lb: (LEVEL_ORDER.get(lb, 9), lb))
        add("| benchmark | " + " | ".join(crit_levels) + " |")
        add("|---|" + "---|" * len(crit_levels))
        for name, key in crit_rows():
            if any(f"{key}/{lv}" in crit for lv in crit_levels):
                add(f"| {name} | " + " | ".join(fmt_us(crit[f'{key}/{lv}'] / 1e3) if f"{key}/{lv}" in crit else "—" for lv in crit_levels) + " |")
        add("")
        add("Criterion ids are `group/stage/level` (e.g. `demo_z8/decoder/avx512`). The stage rows do not")
        add("add up exactly to the step: the step also pushes the history and copies the latent, and each")
        add("stage is measured warm in isolation.")
        add("")
        render_precision(add, crit, labels)
    add("")
    render_batch(add, crit)

    # ---- work ----
    add("## Work per frame (multiply-adds, from the model's shapes)")
    add("")
    add("Counted by `run_peers.py` from the demo files (`count_macs`): dense = weight multiply-adds,")
    add("sparse = one multiply-add per stored operator entry and channel (ChebConv: K-1 operator products")
    add("over the input channels; the recurrence's `2 L T - T` subtraction is not counted).")
    add("")
    add("| part | dense MACs | sparse MACs |")
    add("|---|---|---|")
    for name, d, s in r["macs"]:
        add(f"| {name} | {d:,} | {s:,} |")
    add(f"| **total** | **{dense_macs:,}** | **{total_macs - dense_macs:,}** |")
    add("")
    add(f"Total {total_macs / 1e6:.1f} M multiply-adds = {2 * total_macs / 1e6:.1f} MFLOP per frame.")
    add("The last Chebyshev convolution is counted at full size (6 x 6890 x 16 x 3); its operator only")
    add("couples the first 27 vertices, so for the rest it is a per-vertex linear map (a kernel that")
    add("exploits that does less work than counted here). Shape blend shapes are cached per character")
    add("(smplx recomputes them, 10 x 20670, every frame).")
    if r.get("upsampled_pairs"):
        c, e = r["upsampled_pairs"]
        add(f"libdsnet evaluates the up-sampling + convolution pairs on the coarse side (docs/KERNELS.md,")
        add(f"*Up-sampled input*): {e / 1e6:.1f} M multiply-adds for them instead of the {c / 1e6:.1f} M counted above;")
        add("the fractions of peak below are of the counted (model) work.")
    add("")
    add("### Fraction of peak")
    add("")
    if peak is None:
        add("No FMA peak: run `cargo bench --bench kernels -- fma_peak` before this script (or give `--peak`).")
        add("")
    else:
        add(f"Peak: one core {peak[0]:.1f} GFLOP/s f32 FMA, {peak[1]}. Achieved = 2 x MACs / median time,")
        add("MACs as counted above (the model's work).")
        add("")
    peak = peak[0] if peak else None

    def of_peak(gf):
        return f"{100 * gf / peak:.1f} %" if peak else "—"

    add("| libdsnet level | full pipeline median | GFLOP/s | of peak |")
    add("|---|---|---|---|")
    for lv in levels:
        v = lib.get(f"pipeline/{lv}")
        if v:
            gf = 2 * total_macs / (v["median_us"] * 1e-6) / 1e9
            add(f"| {lv} | {fmt_us(v['median_us'])} | {gf:.1f} | {of_peak(gf)} |")
    add("")
    dec_macs = sum(d + sp for name, d, sp in r["macs"] if name.startswith("decoder") or name.startswith("denormalize"))
    dec_rows = [(lv, crit.get(f"demo_z8/decoder/{lv}")) for lv in levels if crit.get(f"demo_z8/decoder/{lv}")]
    if dec_rows:
        pc, pe = r.get("upsampled_pairs", (0, 0))
        ex_macs = dec_macs - pc + pe
        add(f"The decoder alone ({dec_macs / 1e6:.1f} M multiply-adds counted, {ex_macs / 1e6:.1f} M as libdsnet evaluates it")
        add("with the up-sampled pairs on the coarse side and the 16 -> 3 layer still counted at full size;")
        add("criterion `demo_z8/decoder`):")
        add("")
        add("| libdsnet level | decoder median | GFLOP/s counted | of peak | GFLOP/s executed | of peak |")
        add("|---|---|---|---|---|---|")
        for lv, ns in dec_rows:
            gf, ge = 2 * dec_macs / ns, 2 * ex_macs / ns
            add(f"| {lv} | {fmt_us(ns / 1e3)} | {gf:.1f} | {of_peak(gf)} | {ge:.1f} | {of_peak(ge)} |")
        add("")
    add("The pose blend shapes are memory bound (17 MB of f32 weights per frame), so they cannot reach")
    add("the FMA peak; the fractions above are over the whole frame and the whole decoder.")
    add("")

    # ---- goals ----
    add("## Against the goals of issue 4 (one character on one core unless stated)")
    add("")
    add("| goal | target | measured now | source |")
    add("|---|---|---|---|")
    pb = lib.get(f"pipeline/{best}", {}).get("median_us")
    goals = [
        ("full pipeline", "<= 1.0 ms", fmt_us(pb) if pb else "—", f"peers, {best}"),
        ("decoder alone", "<= 0.6 ms", fmt_us(crit[f"demo_z8/decoder/{best}"] / 1e3) if f"demo_z8/decoder/{best}" in crit else "—", f"criterion demo_z8/decoder/{best}"),
        ("SMPL alone (dense f32 pose blend shapes)", "<= 0.4 ms", fmt_us(crit[f"smpl/step/{best}"] / 1e3) if f"smpl/step/{best}" in crit else cell(lib, f"smpl/{best}"), f"criterion smpl/step/{best}"),
        ("slides' network step", "<= 5 µs", fmt_us(crit[f"slides_network/step/{best}"] / 1e3) if f"slides_network/step/{best}" in crit else cell(lib, f"slides_network/{best}"), f"criterion slides_network/step/{best}"),
        ("vs PyTorch eager (same model)", ">= 19x faster", ratio(tor, "pipeline", pb) if pb else "—", "peers"),
        ("vs ONNX Runtime (same model)", ">= 29x faster", ratio(onx, "pipeline", pb) if pb else "—", "peers"),
        fast_goal(crit, best),
        smpl16_goal(crit, best),
        batch_goal(crit),
    ]
    for g in goals:
        add("| " + " | ".join(g) + " |")
    add("")
    add("The peers' times here are this run's, on this machine; issue 4 quotes ~19 ms (PyTorch) and")
    add("~29 ms (ONNX Runtime) for its own implementation of the research pipeline. The torch module here")
    add("is written for speed (one matmul per Chebyshev convolution over the stacked T_k, all four LSTM gates in one matmul),")
    add("so it is a stronger baseline than a line-by-line port.")
    add("")
    add("## Against the goals of issue 14 (one character on one core unless stated)")
    add("")
    add("Times from criterion (the whole-step bench is the judge: the decoder runs right after the pose")
    add("blend shapes there), ratios from the peers run above (libdsnet and the peers on one thread).")
    add("")
    add("| goal | target | measured now | met | source |")
    add("|---|---|---|---|---|")
    for g in issue14_goals(r, crit, best):
        add("| " + " | ".join(g) + " |")
    add("")

    # ---- how ----
    add("## How it was measured")
    add("")
    add("- criterion (`benches/pipeline.rs`, `benches/network.rs`): warm-up 1 s, 3 s measurement, 30")
    add("  samples per benchmark, release profile; one character, the calling thread only (the `-2t`")
    add("  modes: the calling thread and one worker, `threads = 2`, `parallel_step`). The motion is")
    add("  a walk with every joint moving (all 207 pose-feature entries non-zero, so every pose blend")
    add("  shape row is used) and the root moving forward 1.2 m/s. Reduced-precision modes run at the best")
    add("  level only, for the stages they change.")
    add("- criterion batches (`benches/batch.rs`): flat sampling, warm-up 1 s, 5 s measurement, 10")
    add("  samples; one iteration = one batch step of every character; the model's worker threads are")
    add("  started at load (`ModelParams::threads`), so the 2-thread rows use both cores of the box.")
    add(f"- peers (`benches/peers/run_peers.py`): {r['frames']} timed frames after a warm-up per measurement")
    add("  (5x as many for the slides' network), `time.perf_counter_ns` around each frame, median.")
    add("  The contenders of one row (every libdsnet level and mode, PyTorch, ONNX Runtime) are timed")
    add("  interleaved, in turns of 10 frames, so load from other jobs hits them alike and the ratios")
    add("  stay fair even when the absolute numbers move. The two-core libdsnet rows use both cores during")
    add("  their turns; every other contender uses one.")
    add("  `torch.set_num_threads(1)`, `torch.set_num_interop_threads(1)`, `torch.inference_mode()`;")
    add("  ONNX Runtime `intra_op_num_threads=1`, `inter_op_num_threads=1`, sequential, all graph")
    add(f"  optimizations, CPU provider (exporter: {onx.get('exporter', '—')}). Recurrent state is carried")
    add("  between frames in all three. libdsnet loads the same two files the torch model reads.")
    add("")
    add("### Machine")
    add("")
    add("```")
    for ln in r["machine"]["lscpu"]:
        add(ln)
    la = r["machine"]["load"]
    lb = r["machine"].get("load_before", la)
    add(f"load average (1/5/15 min) before the peers timing: {lb[0]:.2f} {lb[1]:.2f} {lb[2]:.2f}, after: {la[0]:.2f} {la[1]:.2f} {la[2]:.2f}")
    add("(2 cores shared with other jobs: a load above ~1 inflates the medians; p10 is the least disturbed)")
    add(f"Python {r['machine']['python']}, PyTorch {tor.get('version', '?')}, ONNX Runtime {onx.get('version', '—')}")
    add("```")
    add("")
    add("## Reproduce")
    add("")
    add("```sh")
    add("# everything (criterion benches, then the peers run, then this file):")
    add("benches/peers/regenerate.sh            # PYTHON=/path/to/venv/bin/python to pick the interpreter")
    add("")
    add("# or step by step:")
    add("cargo build --release --lib")
    add("cargo bench --bench pipeline --bench network --bench batch")
    add("python benches/peers/run_peers.py --write-doc docs/PERFORMANCE.md")
    add("# re-render this file from a saved run (--json) and the current criterion results:")
    add("python benches/peers/run_peers.py --from-json results.json --write-doc docs/PERFORMANCE.md")
    add("# a fresh venv with the peers' packages (not a CI requirement):")
    add("benches/peers/run_peers.sh --write-doc docs/PERFORMANCE.md")
    add("```")
    add("")
    return "\n".join(L)


if __name__ == "__main__":
    main()
