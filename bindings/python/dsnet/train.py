"""Training DSNet's research architecture on simulated (or captured) soft-tissue offsets, with
PyTorch (the optional extra ``dsnet[train]``), and exporting it for libdsnet (docs/TRAINING.md).

The model is the research code's, with its parameter names, so :func:`dsnet.export.from_research`
exports it: ``lstm`` (LSTM 204 -> 16, 2 layers) -> ``feat_layer`` (dense 16 -> z) -> ``dec_lin``
(dense z -> V_coarsest x 32, relu) -> per level up-sampling and ``cheb_dec.{i}`` (Chebyshev
convolutions, K = 6, relu) -> the last ``cheb_dec`` (no bias, linear, the coarsest graph
embedded in a full-size operator), on the mesh hierarchy of the body (for the demo body: the
demo dynamics' hierarchy 6890 -> 1723 -> 431 -> 108 -> 27, read from a dynamics file made for
it, so that the trained model runs on exactly the operators libdsnet's demo uses).

Training is in two stages, as the research code trains (a mesh autoencoder on the offsets, then
the recurrent network to its latents), with one simplification that keeps it within a CPU
budget: the autoencoder's encoder is the fixed linear PCA projection of the normalized offsets
onto their first z principal directions, so stage 1 trains the CoMA decoder alone (latent ->
offsets, loss in metres), and stage 2 trains the LSTM and dense head on libdsnet's research
features to predict those latents (the sequence from frame 2, the research start-up). A short
optional stage 3 fine-tunes the whole chain end to end on the offsets.

Inputs are normalized by ``input.mean``/``input.std`` of the training features and outputs by
``output.mean``/``output.std`` of the training offsets (per vertex coordinate, std floored at
0.1 mm), both stored in the exported file.
"""

from __future__ import annotations

import json
import time
from dataclasses import dataclass
from typing import Dict, List, Optional, Sequence

import numpy as np

#: Chebyshev order, filters (encoder order) and LSTM size of the research architecture.
ORDER = 6
FILTERS = (16, 16, 16, 32, 32)
HIDDEN = 16
LSTM_LAYERS = 2
#: Floor of ``output.std`` (metres): vertices that never move keep a finite scale.
OUTPUT_STD_FLOOR = 1e-4
#: Floor of ``input.std`` relative to the largest std of its feature block.
INPUT_STD_FLOOR = 1e-3


@dataclass
class Hierarchy:
    """A mesh hierarchy: vertex counts (finest first), the edges [E_l, 2] of every level and the
    up-sampling matrices ``upsample[l]`` [V_l, V_{l+1}] as (indptr, indices, values)."""

    sizes: List[int]
    edges: List[np.ndarray]
    upsample: List[tuple]

    def graph_tensors(self, mean: np.ndarray, std: np.ndarray) -> Dict[str, np.ndarray]:
        """The research code's graph file (``adjacency.{l}``, ``upsample.{l}.*``, ``mean``,
        ``std``) that :func:`dsnet.export.from_research` reads."""
        out: Dict[str, np.ndarray] = {}
        for level, e in enumerate(self.edges):
            out[f"adjacency.{level}"] = np.ascontiguousarray(e.T.astype(np.int32))
        for level, (indptr, indices, values) in enumerate(self.upsample):
            rows = np.repeat(np.arange(len(indptr) - 1), np.diff(indptr))
            out[f"upsample.{level}.indices"] = np.stack([rows, indices]).astype(np.int32)
            out[f"upsample.{level}.values"] = values.astype(np.float32)
            out[f"upsample.{level}.shape"] = np.array([self.sizes[level], self.sizes[level + 1]], dtype=np.int32)
        out["mean"] = mean.reshape(-1, 3).astype(np.float32)
        out["std"] = std.reshape(-1, 3).astype(np.float32)
        return out


def hierarchy_from_dynamics_file(path_or_bytes) -> Hierarchy:
    """The mesh hierarchy of a CoMA-decoder dynamics file (e.g. the demo dynamics written by
    ``cargo run --release --example write_demo``): the up-sampling stages give the matrices,
    the Chebyshev convolutions' Laplacians the levels' edges (their sparsity pattern: the
    research Laplacian has one entry per edge and direction, none on the diagonal); the last,
    embedded convolution gives the coarsest level's edges."""
    from ._format import SafetensorsFile

    data = path_or_bytes if isinstance(path_or_bytes, (bytes, bytearray)) else open(path_or_bytes, "rb").read()
    f = SafetensorsFile(bytes(data), "dynamics file")
    stages = json.loads(f.metadata["decoder"])
    ups, laps = [], []
    for i, st in enumerate(stages):
        if st["type"] == "upsample":
            ups.append((f.array(f"decoder.{i}.indptr").astype(np.int64), f.array(f"decoder.{i}.indices").astype(np.int64), f.array(f"decoder.{i}.values").astype(np.float32), int(st["to"]), int(st["from"])))
        elif st["type"] == "cheb_conv":
            indptr = f.array(f"decoder.{i}.laplacian.indptr").astype(np.int64)
            indices = f.array(f"decoder.{i}.laplacian.indices").astype(np.int64)
            rows = np.repeat(np.arange(len(indptr) - 1), np.diff(indptr))
            e = np.stack([rows, indices], 1)
            laps.append(e[e[:, 0] < e[:, 1]])
    # Decoder order: coarse to fine. ups[k] maps level L-1-k to L-2-k.
    ups = ups[::-1]
    sizes = [ups[0][3]] + [u[4] for u in ups]
    edges = laps[:-1][::-1] + [laps[-1]]
    return Hierarchy(sizes=sizes, edges=edges, upsample=[(u[0], u[1], u[2]) for u in ups])


# --------------------------------------------------------------------------------------------
# The PyTorch model (research names)
# --------------------------------------------------------------------------------------------


def _torch():
    import torch

    return torch


def _sparse(torch, rows, cols, vals, shape):
    """A [rows, cols] sparse CSR tensor (torch's CSR support is beta: its warning is silenced)."""
    import warnings

    idx = torch.tensor(np.stack([rows, cols]), dtype=torch.long)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)
        coo = torch.sparse_coo_tensor(idx, torch.tensor(vals, dtype=torch.float32), shape, check_invariants=True)
        return coo.coalesce().to_sparse_csr()


def scaled_laplacian_coo(edges: np.ndarray, num_vertices: int, size: int):
    """``L~ = -D^-1/2 A D^-1/2`` of a graph of ``num_vertices`` embedded in [size, size]: COO
    rows, cols, values (float64 -> float32 as the exporter does)."""
    e = np.asarray(edges, dtype=np.int64)
    rows = np.concatenate([e[:, 0], e[:, 1]])
    cols = np.concatenate([e[:, 1], e[:, 0]])
    deg = np.bincount(rows, minlength=size).astype(np.float64)
    vals = (-1.0 / np.sqrt(deg[rows] * deg[cols])).astype(np.float32)
    return rows, cols, vals


def build_model(hierarchy: Hierarchy, feature_width: int = 204, latent: int = 8):
    """The research architecture as a ``torch.nn.Module`` whose ``state_dict`` has the research
    code's names. ``forward(x [B, T, F]) -> offsets_normalized [B, T, V, 3]``; ``decode(z [N,
    latent]) -> [N, V, 3]``."""
    torch = _torch()
    nn = torch.nn
    sizes = hierarchy.sizes
    levels = len(sizes)
    full = sizes[0]

    class ChebConv(nn.Module):
        def __init__(self, cin, cout, bias=True):
            super().__init__()
            self.weight = nn.Parameter(torch.empty(ORDER, cin, cout))
            nn.init.normal_(self.weight, 0.0, (2.0 / (ORDER * cin)) ** 0.5)
            if bias:
                self.bias = nn.Parameter(torch.zeros(cout))
            else:
                self.register_parameter("bias", None)

        def forward(self, x, lap):  # x [V, B, C]
            v, b, c = x.shape
            t0 = x.reshape(v, b * c)
            t1 = torch.sparse.mm(lap, t0)
            out = torch.matmul(x, self.weight[0]) + torch.matmul(t1.reshape(v, b, c), self.weight[1])
            for k in range(2, ORDER):
                t2 = 2 * torch.sparse.mm(lap, t1) - t0
                out = out + torch.matmul(t2.reshape(v, b, c), self.weight[k])
                t0, t1 = t1, t2
            if self.bias is not None:
                out = out + self.bias
            return out

    class DSNet(nn.Module):
        def __init__(self):
            super().__init__()
            self.lstm = nn.LSTM(feature_width, HIDDEN, num_layers=LSTM_LAYERS, batch_first=True)
            self.feat_layer = nn.Linear(HIDDEN, latent)
            self.coarsest = sizes[-1]
            self.top = FILTERS[-1]
            self.dec_lin = nn.Linear(latent, self.coarsest * self.top)
            convs = []
            channels = self.top
            for level in range(levels - 2, -1, -1):
                convs.append(ChebConv(channels, FILTERS[level]))
                channels = FILTERS[level]
            convs.append(ChebConv(channels, 3, bias=False))
            self.cheb_dec = nn.ModuleList(convs)
            self.ups = []
            self.laps = []
            for level in range(levels - 2, -1, -1):
                indptr, indices, values = hierarchy.upsample[level]
                rows = np.repeat(np.arange(len(indptr) - 1), np.diff(indptr))
                self.ups.append(_sparse(torch, rows, indices, values, (sizes[level], sizes[level + 1])))
                r, c, v = scaled_laplacian_coo(hierarchy.edges[level], sizes[level], sizes[level])
                self.laps.append(_sparse(torch, r, c, v, (sizes[level], sizes[level])))
            r, c, v = scaled_laplacian_coo(hierarchy.edges[-1], sizes[-1], full)
            self.last_lap = _sparse(torch, r, c, v, (full, full))

        def decode(self, z):  # z [N, latent] -> [N, V, 3]
            n = z.shape[0]
            x = torch.relu(self.dec_lin(z)).reshape(n, self.coarsest, self.top).transpose(0, 1)  # [V, N, C]
            for up, lap, conv in zip(self.ups, self.laps, self.cheb_dec):
                v, b, c = x.shape
                x = torch.sparse.mm(up, x.reshape(v, b * c)).reshape(up.shape[0], b, c)
                x = torch.relu(conv(x, lap))
            x = self.cheb_dec[-1](x, self.last_lap)
            return x.transpose(0, 1)

        def latents(self, x):  # x [B, T, F] (normalized features) -> [B, T, latent]
            h, _ = self.lstm(x)
            return self.feat_layer(h)

        def forward(self, x):
            z = self.latents(x)
            b, t, _ = z.shape
            return self.decode(z.reshape(b * t, -1)).reshape(b, t, full, 3)

    return DSNet()


# --------------------------------------------------------------------------------------------
# Data and training
# --------------------------------------------------------------------------------------------


def normalization(motions, feature_blocks: Sequence[int] = (66, 3, 3, 66, 66)):
    """``input.mean``/``input.std`` (per feature, std floored at :data:`INPUT_STD_FLOOR` of its
    block's largest) and ``output.mean``/``output.std`` (per vertex coordinate, std floored at
    :data:`OUTPUT_STD_FLOOR`) of the training motions."""
    feats = np.concatenate([m["features"] for m in motions]).astype(np.float64)
    in_mean, in_std = feats.mean(0), feats.std(0)
    start = 0
    for width in feature_blocks:
        block = in_std[start : start + width]
        in_std[start : start + width] = np.maximum(block, INPUT_STD_FLOOR * max(block.max(), 1e-12))
        start += width
    in_std = np.where(in_std > 0, in_std, 1.0)
    total = sum(len(m["offsets"]) - 2 for m in motions)
    s1 = sum(m["offsets"][2:].astype(np.float64).sum(0) for m in motions)
    out_mean = s1 / total
    s2 = sum(((m["offsets"][2:].astype(np.float64) - out_mean) ** 2).sum(0) for m in motions)
    out_std = np.maximum(np.sqrt(s2 / total), OUTPUT_STD_FLOOR)
    return in_mean.astype(np.float32), in_std.astype(np.float32), out_mean.reshape(-1).astype(np.float32), out_std.reshape(-1).astype(np.float32)


def pca_basis(y: np.ndarray, k: int, seed: int = 0, power: int = 3) -> np.ndarray:
    """The first ``k`` principal directions [D, k] of the rows of ``y`` [N, D] (randomized SVD
    with ``power`` power iterations; ``y`` is centred by the caller)."""
    rng = np.random.default_rng(seed)
    q = np.linalg.qr(y.T @ rng.standard_normal((y.shape[0], k + 10)))[0]
    for _ in range(power):
        q = np.linalg.qr(y.T @ (y @ q))[0]
    small = y @ q  # [N, k + 10]
    _, _, vt = np.linalg.svd(small, full_matrices=False)
    return (q @ vt.T[:, :k]).astype(np.float32)


@dataclass
class TrainConfig:
    """Sizes and schedules of the three stages."""

    latent: int = 8
    decoder_epochs: int = 5
    decoder_batch: int = 32
    decoder_frame_stride: int = 6
    decoder_lr: float = 3e-3
    lstm_epochs: int = 300
    lstm_lr: float = 1e-2
    finetune_epochs: int = 0
    finetune_window: int = 32
    finetune_lr: float = 5e-4
    seed: int = 0
    threads: int = 1


def train(motions, hierarchy: Hierarchy, config: Optional[TrainConfig] = None, log=print):
    """Trains the model on ``motions`` (dicts with ``features`` [F - 2, 204] and ``offsets``
    [F, V, 3], see :mod:`dsnet.sim_dataset`). Returns ``(model, norms, report)``: the torch
    module, the normalization ``(in_mean, in_std, out_mean, out_std)`` and a dict of timings
    and losses."""
    torch = _torch()
    cfg = config or TrainConfig()
    torch.set_num_threads(cfg.threads)
    torch.manual_seed(cfg.seed)
    report: Dict[str, float] = {}
    norms = normalization(motions)
    in_mean, in_std, out_mean, out_std = norms
    model = build_model(hierarchy, motions[0]["features"].shape[1], cfg.latent)
    v = hierarchy.sizes[0]

    # Stage 1: the decoder on PCA latents of the normalized offsets (loss in metres).
    start = time.perf_counter()
    ys = np.concatenate([((m["offsets"][2 :: cfg.decoder_frame_stride].reshape(-1, 3 * v) - out_mean) / out_std) for m in motions]).astype(np.float32)
    basis = pca_basis(ys, cfg.latent, cfg.seed)
    zs = ys @ basis
    z_scale = float(zs.std()) or 1.0
    basis /= z_scale
    zs /= z_scale
    log(f"stage 1: {len(ys)} frames, PCA basis {basis.shape} (latent scale {z_scale:.3g}), {time.perf_counter() - start:.1f} s")
    std_t = torch.tensor(out_std.reshape(v, 3))
    y_t, z_t = torch.tensor(ys.reshape(-1, v, 3)), torch.tensor(zs)
    dec_params = list(model.dec_lin.parameters()) + list(model.cheb_dec.parameters())
    opt = torch.optim.Adam(dec_params, lr=cfg.decoder_lr)
    steps = cfg.decoder_epochs * ((len(ys) + cfg.decoder_batch - 1) // cfg.decoder_batch)
    sched = torch.optim.lr_scheduler.OneCycleLR(opt, max_lr=cfg.decoder_lr, total_steps=max(steps, 1))
    for epoch in range(cfg.decoder_epochs):
        perm = torch.randperm(len(ys))
        total, count = 0.0, 0
        t0 = time.perf_counter()
        for b in range(0, len(ys), cfg.decoder_batch):
            idx = perm[b : b + cfg.decoder_batch]
            pred = model.decode(z_t[idx])
            loss = (((pred - y_t[idx]) * std_t) ** 2).mean()
            opt.zero_grad()
            loss.backward()
            opt.step()
            sched.step()
            total += float(loss.detach()) * len(idx)
            count += len(idx)
        log(f"stage 1 (decoder) epoch {epoch + 1}/{cfg.decoder_epochs}: rms {np.sqrt(total / count) * 1e3:.3f} mm ({time.perf_counter() - t0:.0f} s)")
    report["decoder_rms_mm"] = float(np.sqrt(total / max(count, 1)) * 1e3)
    report["decoder_seconds"] = time.perf_counter() - start

    # Stage 2: the LSTM and dense head to the latents of every frame from frame 2 on.
    start = time.perf_counter()
    xs = [torch.tensor((m["features"] - in_mean) / in_std) for m in motions]
    targets = [torch.tensor(((m["offsets"][2:].reshape(-1, 3 * v) - out_mean) / out_std) @ basis) for m in motions]
    lengths = [len(x) for x in xs]
    longest = max(lengths)
    x_pad = torch.zeros(len(xs), longest, xs[0].shape[1])
    z_pad = torch.zeros(len(xs), longest, cfg.latent)
    mask = torch.zeros(len(xs), longest, 1)
    for i, (x, z) in enumerate(zip(xs, targets)):
        x_pad[i, : len(x)] = x
        z_pad[i, : len(z)] = z
        mask[i, : len(x)] = 1.0
    rnn_params = list(model.lstm.parameters()) + list(model.feat_layer.parameters())
    opt = torch.optim.Adam(rnn_params, lr=cfg.lstm_lr)
    sched = torch.optim.lr_scheduler.OneCycleLR(opt, max_lr=cfg.lstm_lr, total_steps=max(cfg.lstm_epochs, 1))
    for epoch in range(cfg.lstm_epochs):
        z = model.latents(x_pad)
        loss = (((z - z_pad) ** 2) * mask).sum() / (mask.sum() * cfg.latent)
        opt.zero_grad()
        loss.backward()
        torch.nn.utils.clip_grad_norm_(rnn_params, 1.0)
        opt.step()
        sched.step()
        if (epoch + 1) % max(cfg.lstm_epochs // 10, 1) == 0:
            log(f"stage 2 (LSTM) epoch {epoch + 1}/{cfg.lstm_epochs}: latent mse {float(loss.detach()):.4f}")
    report["lstm_latent_mse"] = float(loss.detach())
    report["lstm_seconds"] = time.perf_counter() - start

    # Stage 3 (optional): end to end. The LSTM runs over each whole sequence from frame 2 (its
    # state is zero there, as at run time); the decoder and the loss (metres) take
    # ``finetune_window`` random frames of it, so one motion costs one decoder batch.
    if cfg.finetune_epochs:
        start = time.perf_counter()
        params = list(model.parameters())
        opt = torch.optim.Adam(params, lr=cfg.finetune_lr)
        mean_t = out_mean.reshape(v, 3)
        for epoch in range(cfg.finetune_epochs):
            total, count = 0.0, 0
            for i in torch.randperm(len(xs)).tolist():
                m = motions[i]
                frames = len(xs[i])
                pick = np.sort(np.random.default_rng(cfg.seed + 1000 * epoch + i).choice(frames, min(frames, cfg.finetune_window), replace=False))
                y = torch.tensor(((m["offsets"][2:][pick] - mean_t) / out_std.reshape(v, 3)).astype(np.float32))
                z = model.latents(xs[i][None])[0, torch.tensor(pick)]
                loss = (((model.decode(z) - y) * std_t) ** 2).mean()
                opt.zero_grad()
                loss.backward()
                torch.nn.utils.clip_grad_norm_(params, 1.0)
                opt.step()
                total += float(loss.detach()) * len(pick)
                count += len(pick)
            log(f"stage 3 (end to end) epoch {epoch + 1}/{cfg.finetune_epochs}: rms {np.sqrt(total / count) * 1e3:.3f} mm")
        report["finetune_rms_mm"] = float(np.sqrt(total / max(count, 1)) * 1e3)
        report["finetune_seconds"] = time.perf_counter() - start
    return model, norms, report


def export(model, hierarchy: Hierarchy, norms, rest_template: np.ndarray, source: str = "dsnet.train"):
    """The trained model as a :class:`dsnet.export.DynamicsModel` through the research-code
    exporter (:func:`dsnet.export.from_research`), with the input normalization and the body's
    ``rest_shape`` fingerprint added."""
    from . import export as ex
    from ._format import SafetensorsFile, rest_shape_fingerprint, serialize_safetensors, f32_tensor, i32_tensor

    in_mean, in_std, out_mean, out_std = norms
    sd = {k: v.detach().cpu().numpy() for k, v in model.state_dict().items()}
    graph = hierarchy.graph_tensors(out_mean, out_std)
    tensors = {k: (i32_tensor(v, k) if v.dtype == np.int32 else f32_tensor(v, k)) for k, v in graph.items()}
    graph_file = SafetensorsFile(serialize_safetensors(tensors, {}), "graph")
    dm = ex.from_research(sd, graph_file, frame_rate=60.0, num_joints=24, source=source)
    dm.input_mean = in_mean
    dm.input_std = in_std
    dm.body["rest_shape"] = rest_shape_fingerprint(np.asarray(rest_template, dtype=np.float32))
    dm.validate()
    return dm


def predict_torch(model, norms, features: np.ndarray) -> np.ndarray:
    """The PyTorch model's dynamic offsets [F - 2, V, 3] (metres) of one motion's features."""
    torch = _torch()
    in_mean, in_std, out_mean, out_std = norms
    with torch.no_grad():
        y = model(torch.tensor((features - in_mean) / in_std)[None])[0].double().numpy()
    v = y.shape[1]
    return (y * out_std.reshape(v, 3) + out_mean.reshape(v, 3)).astype(np.float32)


def predict_libdsnet(path_or_bytes, poses: np.ndarray, transl: np.ndarray, betas=None, body=None) -> np.ndarray:
    """libdsnet's dynamic offsets [F, V, 3] of a motion with the dynamics file (path or bytes)
    on ``body`` (a body file's path or bytes; None: the demo body)."""
    import dsnet

    model = dsnet.Model(body=body, dynamics=path_or_bytes, teleport_distance=0.0)
    ch = model.character(betas)
    out = np.empty((len(poses), model.num_vertices, 3), np.float32)
    for i in range(len(poses)):
        ch.step(poses[i], transl[i])
        out[i] = ch.dynamic_offsets
    return out


# --------------------------------------------------------------------------------------------
# Evaluation
# --------------------------------------------------------------------------------------------


def evaluate(dynamics, motions, regions: Dict[str, np.ndarray], first_frame: int = 2, body=None) -> Dict[str, Dict[str, float]]:
    """The quality table of a dynamics file (path or bytes, for ``body``: a body file's path or
    bytes, None for the demo body) on held-out
    ``motions``: per region (and ``"all"``), the mean and 99th percentile of the posed vertex
    error (mm) of libdsnet's prediction against the simulated surface, and of predicting no
    dynamics at all, over every frame from ``first_frame`` on (the research start-up's first
    offsets) and every vertex of the region. The simulated surface is the body posed by libdsnet
    with the simulated rest-pose offsets (it equals the simulation's to 2e-6 m,
    tests/test_simulate.py)."""
    import dsnet

    model = dsnet.Model(body=body, dynamics=dynamics, teleport_distance=0.0)
    errors = {"dsnet": [], "none": []}
    for m in motions:
        ch = model.character(m.get("betas"))
        ref = model.character(m.get("betas"))
        zero = np.zeros((model.num_vertices, 3), np.float32)
        for i in range(len(m["poses"])):
            pred = ch.step(m["poses"][i], m["transl"][i])
            if i < first_frame:
                continue
            sim = ref.pose_with_offsets(m["poses"][i], m["transl"][i], m["offsets"][i])
            still = ref.pose_with_offsets(m["poses"][i], m["transl"][i], zero)
            errors["dsnet"].append(np.linalg.norm(pred - sim, axis=1))
            errors["none"].append(np.linalg.norm(still - sim, axis=1))
        ch.close()
        ref.close()
    err = {k: np.stack(v) * 1e3 for k, v in errors.items()}  # [frames, V] mm
    table: Dict[str, Dict[str, float]] = {}
    for name, mask in list(regions.items()) + [("all", np.ones(model.num_vertices, bool))]:
        row = {}
        for k, e in err.items():
            sel = e[:, mask]
            row[f"{k}_mean"] = float(sel.mean())
            row[f"{k}_p99"] = float(np.percentile(sel, 99))
        table[name] = row
    return table


def table_markdown(table: Dict[str, Dict[str, float]]) -> str:
    """The quality table as Markdown (mm)."""
    lines = [
        "| region | DSNet mean | DSNet 99th pct | no dynamics mean | no dynamics 99th pct |",
        "| --- | ---: | ---: | ---: | ---: |",
    ]
    for name, r in table.items():
        lines.append(f"| {name} | {r['dsnet_mean']:.2f} | {r['dsnet_p99']:.2f} | {r['none_mean']:.2f} | {r['none_p99']:.2f} |")
    return "\n".join(lines)


# --------------------------------------------------------------------------------------------
# Users' data and the command line
# --------------------------------------------------------------------------------------------


def read_pc2(path: str) -> np.ndarray:
    """A PC2 point cache (``POINTCACHE2``, version 1: signature, int32 version, int32 points,
    float32 start frame, float32 sample rate, int32 samples, then float32 x y z per point and
    sample) as [samples, points, 3] float32."""
    import struct

    with open(path, "rb") as f:
        header = f.read(32)
        if len(header) < 32 or header[:12] != b"POINTCACHE2\0":
            raise ValueError(f"{path}: not a PC2 file (no POINTCACHE2 signature)")
        version, points, _start, _rate, samples = struct.unpack("<iiffi", header[12:32])
        if version != 1 or points <= 0 or samples < 0:
            raise ValueError(f"{path}: unsupported PC2 header (version {version}, {points} points, {samples} samples)")
        data = np.frombuffer(f.read(), "<f4")
    if data.size < samples * points * 3:
        raise ValueError(f"{path}: {data.size} values, the header promises {samples} x {points} x 3")
    return data[: samples * points * 3].reshape(samples, points, 3).copy()


def rest_pose_offsets(model, poses, transl, vertices, betas=None) -> np.ndarray:
    """The rest-pose dynamic offsets [F, V, 3] of posed mesh sequences ``vertices`` [F, V, 3]:
    their difference from the body skinned by libdsnet (no dynamics), mapped back by the inverse
    of each vertex's blended skinning transform (what DSNet predicts)."""
    joints, weights = model.skinning_weights()
    ch = model.character(betas)
    out = np.empty(np.shape(vertices), np.float32)
    for i in range(len(poses)):
        skinned = ch.step(poses[i], transl[i])
        rot = ch.skinning_transforms[:, :3, :3]
        blended = np.einsum("vk,vkab->vab", weights, rot[joints]).astype(np.float64)
        out[i] = np.linalg.solve(blended, (np.asarray(vertices[i], np.float64) - skinned)[..., None])[..., 0]
    ch.close()
    return out


def load_folder(folder: str, model=None, body=None, log=print) -> List[dict]:
    """The motions of a training folder: every ``*.npz`` with ``poses`` [F, 3 J] and ``transl``
    [F, 3] (optional ``betas``) and either ``offsets`` [F, V, 3] (rest-pose dynamic offsets),
    ``vertices`` [F, V, 3] (posed meshes, same topology as the body) or a ``.pc2`` file of the
    same name holding the posed meshes. Research features are computed with libdsnet when the
    file has none, by ``model`` (a :class:`dsnet.Model` with research feature input for the
    body; default: the demo body with the demo dynamics); posed meshes are compared with
    ``body`` (a :class:`dsnet.Model` of the same body without dynamics; default: the demo
    body)."""
    import glob
    import os

    import dsnet
    from .sim_dataset import research_features

    model = model if model is not None else dsnet.Model(dynamics="demo", teleport_distance=0.0)
    body = body if body is not None else dsnet.Model()
    if body.has_dynamics:
        raise ValueError("load_folder: body must be a model without dynamics (its skinning is the reference)")
    paths = sorted(glob.glob(os.path.join(folder, "*.npz")))
    if not paths:
        raise ValueError(f"{folder}: no .npz motion files")
    out = []
    for p in paths:
        with np.load(p) as z:
            m = {k: z[k] for k in z.files}
        m["path"] = p
        for key in ("poses", "transl"):
            if key not in m:
                raise ValueError(f"{p}: missing array {key!r}")
        frames = len(m["poses"])
        if "offsets" not in m:
            verts = m.get("vertices")
            pc2 = os.path.splitext(p)[0] + ".pc2"
            if verts is None and os.path.exists(pc2):
                verts = read_pc2(pc2)
            if verts is None:
                raise ValueError(f"{p}: needs 'offsets' or 'vertices' (or {os.path.basename(pc2)})")
            if verts.shape != (frames, body.num_vertices, 3):
                raise ValueError(f"{p}: meshes have shape {list(verts.shape)}, expected [{frames}, {body.num_vertices}, 3]")
            m["offsets"] = rest_pose_offsets(body, m["poses"], m["transl"], verts, m.get("betas"))
        if m["offsets"].shape != (frames, body.num_vertices, 3):
            raise ValueError(f"{p}: offsets have shape {list(m['offsets'].shape)}, expected [{frames}, {body.num_vertices}, 3]")
        if frames < 4:
            raise ValueError(f"{p}: {frames} frames; training needs at least 4 (2 start-up frames)")
        if "features" not in m:
            m["features"] = research_features(m["poses"], m["transl"], model)
        out.append(m)
    log(f"{folder}: {len(out)} motions, {sum(len(m['poses']) for m in out)} frames")
    return out


def default_sizes(num_vertices: int, levels: int = 5) -> List[int]:
    """The research code's level sizes: each a quarter of the previous, rounded up (6890 ->
    1723 -> 431 -> 108 -> 27 for SMPL)."""
    sizes = [int(num_vertices)]
    for _ in range(levels - 1):
        sizes.append(max(3, -(-sizes[-1] // 4)))
    return sizes


def main(argv: Optional[Sequence[str]] = None) -> int:
    """``python -m dsnet.train DATA -o OUT.dsnet.safetensors`` (see docs/TRAINING.md)."""
    import argparse

    import dsnet
    from .simulate import BodyRig, body_regions

    parser = argparse.ArgumentParser(prog="python -m dsnet.train", description="Train DSNet's research architecture on a folder of motions with simulated or captured meshes, and export it for libdsnet.")
    parser.add_argument("data", help="folder of .npz motions (poses, transl, offsets or vertices or a .pc2 beside)")
    parser.add_argument("-o", "--output", required=True, help="the .dsnet.safetensors to write")
    parser.add_argument("--heldout", help="folder of held-out motions (default: the last --heldout-fraction of DATA)")
    parser.add_argument("--heldout-fraction", type=float, default=0.2)
    parser.add_argument("--hierarchy-from", help="a dynamics file made for the body whose CoMA hierarchy to use (default: built by dsnet.hierarchy, the demo's builder, with levels of V/4, V/16, ...: on the demo body the same as the demo dynamics')")
    parser.add_argument("--body", help="the .body.safetensors the meshes are of (default: the embedded demo body)")
    parser.add_argument("--latent", type=int, default=8)
    parser.add_argument("--decoder-epochs", type=int, default=TrainConfig.decoder_epochs)
    parser.add_argument("--decoder-frame-stride", type=int, default=TrainConfig.decoder_frame_stride)
    parser.add_argument("--lstm-epochs", type=int, default=TrainConfig.lstm_epochs)
    parser.add_argument("--finetune-epochs", type=int, default=0)
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--report", help="write the timings and the quality table as JSON here")
    args = parser.parse_args(argv)

    start = time.perf_counter()
    body_bytes = open(args.body, "rb").read() if args.body else None
    body = dsnet.Model(body=body_bytes)
    rest = body.character().shaped_template
    if args.hierarchy_from:
        hierarchy = hierarchy_from_dynamics_file(args.hierarchy_from)
    else:
        from . import hierarchy as hb

        hierarchy = hb.build(rest, body.faces, default_sizes(body.num_vertices))
        print(f"mesh hierarchy {hierarchy.sizes} built in {time.perf_counter() - start:.1f} s")
    if hierarchy.sizes[0] != body.num_vertices:
        raise SystemExit(f"python -m dsnet.train: the hierarchy has {hierarchy.sizes[0]} vertices, the body {body.num_vertices}")
    # libdsnet computes the research features: with an untrained model of the architecture
    # for this body (features do not depend on the weights).
    width = 9 * 22 + 6
    blank = build_model(hierarchy, width, args.latent)
    v3 = 3 * body.num_vertices
    blank_norms = (np.zeros(width, np.float32), np.ones(width, np.float32), np.zeros(v3, np.float32), np.ones(v3, np.float32))
    feature_model = dsnet.Model(body=body_bytes, dynamics=export(blank, hierarchy, blank_norms, rest).to_bytes(), teleport_distance=0.0)
    motions = load_folder(args.data, feature_model, body)
    if args.heldout:
        heldout = load_folder(args.heldout, feature_model, body)
    else:
        k = max(1, int(round(len(motions) * args.heldout_fraction))) if len(motions) > 1 and args.heldout_fraction > 0 else 0
        motions, heldout = motions[: len(motions) - k], motions[len(motions) - k :]
    cfg = TrainConfig(latent=args.latent, decoder_epochs=args.decoder_epochs, decoder_frame_stride=args.decoder_frame_stride, lstm_epochs=args.lstm_epochs, finetune_epochs=args.finetune_epochs, threads=args.threads, seed=args.seed)
    frames = sum(len(m["poses"]) for m in motions)
    print(f"training on {len(motions)} motions ({frames} frames), {len(heldout)} held out")
    model, norms, report = train(motions, hierarchy, cfg)
    dm = export(model, hierarchy, norms, rest, source=f"dsnet.train: {len(motions)} motions, {frames} frames, latent {cfg.latent}")
    data = dm.to_bytes()
    dm.save(args.output)
    report.update(train_motions=len(motions), train_frames=frames, file_bytes=len(data), total_seconds=time.perf_counter() - start)
    if heldout:
        # The runtime against PyTorch on the first held-out motion, then the quality table.
        pt = predict_torch(model, norms, heldout[0]["features"])
        lib = predict_libdsnet(data, heldout[0]["poses"], heldout[0]["transl"], heldout[0].get("betas"), body_bytes)
        report["runtime_vs_torch_max_m"] = float(np.abs(lib[2:] - pt).max())
        table = evaluate(data, heldout, body_regions(BodyRig(body)), body=body_bytes)
        report["quality"] = table
        report["heldout_frames"] = sum(len(m["poses"]) for m in heldout)
        print(table_markdown(table))
        print(f"libdsnet vs PyTorch: max |difference| {report['runtime_vs_torch_max_m']:.2e} m")
    print(f"wrote {args.output} ({len(data)} bytes) in {report['total_seconds']:.0f} s")
    if args.report:
        with open(args.report, "w") as f:
            json.dump(report, f, indent=1)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())


def torch_model_from_file(path_or_bytes, hierarchy: Optional[Hierarchy] = None):
    """The PyTorch model and normalization ``(model, norms)`` of a dynamics file written by
    :func:`export` (research architecture): the file's weights put back into
    :func:`build_model`'s module (each LSTM's summed bias as ``bias_ih``, ``bias_hh`` zero), to
    compare the runtime with PyTorch on a stored model or to fine-tune it."""
    torch = _torch()
    from ._format import SafetensorsFile

    data = path_or_bytes if isinstance(path_or_bytes, (bytes, bytearray)) else open(path_or_bytes, "rb").read()
    f = SafetensorsFile(bytes(data), "dynamics file")
    h = hierarchy or hierarchy_from_dynamics_file(bytes(data))
    network = json.loads(f.metadata["network"])
    decoder = json.loads(f.metadata["decoder"])
    latent = int(network[-1]["out"])
    model = build_model(h, int(network[0]["in"]), latent)
    sd = {}
    for layer in range(LSTM_LAYERS):
        sd[f"lstm.weight_ih_l{layer}"] = f.array(f"network.{layer}.weight_ih")
        sd[f"lstm.weight_hh_l{layer}"] = f.array(f"network.{layer}.weight_hh")
        sd[f"lstm.bias_ih_l{layer}"] = f.array(f"network.{layer}.bias")
        sd[f"lstm.bias_hh_l{layer}"] = np.zeros_like(f.array(f"network.{layer}.bias"))
    sd["feat_layer.weight"] = f.array(f"network.{LSTM_LAYERS}.weight")
    sd["feat_layer.bias"] = f.array(f"network.{LSTM_LAYERS}.bias")
    sd["dec_lin.weight"] = f.array("decoder.0.weight")
    sd["dec_lin.bias"] = f.array("decoder.0.bias")
    convs = [i for i, st in enumerate(decoder) if st["type"] == "cheb_conv"]
    for k, i in enumerate(convs):
        sd[f"cheb_dec.{k}.weight"] = f.array(f"decoder.{i}.weight")
        if f"decoder.{i}.bias" in f:
            sd[f"cheb_dec.{k}.bias"] = f.array(f"decoder.{i}.bias")
    model.load_state_dict({k: torch.tensor(np.asarray(v, np.float32)) for k, v in sd.items()})
    norms = tuple(np.asarray(f.array(n), np.float32) for n in ("input.mean", "input.std", "output.mean", "output.std"))
    return model, norms
