"""A float64 numpy interpreter of libdsnet dynamics files (docs/FORMAT.md section 2), for tests.

It exists to check exported files against the golden references independently of the Rust
runtime, and to document the format's semantics in executable form. It deliberately shares no
code with ``dsnet.export``: files are read with the ``safetensors`` library itself, and every layer,
feature block and start-up policy is re-implemented here from FORMAT.md. It is slow and simple on
purpose (dense matrices, no preallocation).
"""

from __future__ import annotations

import json
from typing import Dict, List, Optional

import numpy as np
from safetensors import safe_open


def _act(name: str, x: np.ndarray, alpha: Optional[float]) -> np.ndarray:
    if name == "linear":
        return x
    if name == "relu":
        return np.maximum(x, 0.0)
    if name == "leaky_relu":
        return np.where(x > 0, x, (0.01 if alpha is None else alpha) * x)
    if name == "elu":
        a = 1.0 if alpha is None else alpha
        return np.where(x > 0, x, a * (np.exp(np.minimum(x, 0.0)) - 1.0))
    if name == "tanh":
        return np.tanh(x)
    if name == "sigmoid":
        return 1.0 / (1.0 + np.exp(-x))
    raise ValueError(f"unknown activation {name}")


def _sigmoid(x):
    return 1.0 / (1.0 + np.exp(-x))


def _csr_dense(t: Dict[str, np.ndarray], prefix: str, shape) -> np.ndarray:
    indptr, idx, val = t[prefix + "indptr"], t[prefix + "indices"], t[prefix + "values"]
    assert indptr.shape == (shape[0] + 1,) and indptr[0] == 0 and indptr[-1] == idx.size == val.size
    assert np.all(np.diff(indptr) >= 0) and (idx.size == 0 or (idx.min() >= 0 and idx.max() < shape[1]))
    m = np.zeros(shape)
    rows = np.repeat(np.arange(shape[0]), np.diff(indptr))
    np.add.at(m, (rows, idx), val)
    return m


class _Layer:
    """One layer: ``forward(x, state) -> (y, state)``; x is flat."""

    def __init__(self, spec: dict, t: Dict[str, np.ndarray]):
        self.spec, self.t = spec, t
        kind = spec["type"]
        if kind == "cheb_conv":
            V = spec["vertices"]
            self.L = _csr_dense(t, "laplacian.", (V, V))
            assert t["weight"].shape == (spec["order"], spec["in"], spec["out"])
        elif kind == "upsample":
            self.U = _csr_dense(t, "", (spec["to"], spec["from"]))
        elif kind == "dense":
            assert t["weight"].shape == (spec["out"], spec["in"])
        elif kind == "lstm":
            H = spec["hidden"]
            assert t["weight_ih"].shape == (4 * H, spec["in"]) and t["weight_hh"].shape == (4 * H, H)
        elif kind == "gru":
            H = spec["hidden"]
            assert t["weight_ih"].shape == (3 * H, spec["in"]) and t["weight_hh"].shape == (3 * H, H)

    def initial_state(self):
        kind, H = self.spec["type"], self.spec.get("hidden")
        if kind == "lstm":
            return (np.zeros(H), np.zeros(H))
        if kind == "gru":
            return np.zeros(H)
        return None

    def forward(self, x: np.ndarray, state, channels: Optional[int]):
        s, t, kind = self.spec, self.t, self.spec["type"]
        if kind == "dense":
            y = t["weight"] @ x + (t["bias"] if s["bias"] else 0.0)
            return _act(s["activation"], y, s.get("alpha")), state, None
        if kind == "lstm":
            h, c = state
            H = s["hidden"]
            g = t["weight_ih"] @ x + t["weight_hh"] @ h + t["bias"]
            i, f, gg, o = _sigmoid(g[:H]), _sigmoid(g[H : 2 * H]), np.tanh(g[2 * H : 3 * H]), _sigmoid(g[3 * H :])
            c = f * c + i * gg
            h = o * np.tanh(c)
            return h, (h, c), None
        if kind == "gru":
            h = state
            H = s["hidden"]
            gi = t["weight_ih"] @ x + t["bias_ih"]
            gh = t["weight_hh"] @ h + t["bias_hh"]
            r = _sigmoid(gi[:H] + gh[:H])
            z = _sigmoid(gi[H : 2 * H] + gh[H : 2 * H])
            n = np.tanh(gi[2 * H :] + r * gh[2 * H :])
            h = (1 - z) * n + z * h
            return h, h, None
        if kind == "batch_norm":
            y = t["gamma"] * (x - t["mean"]) / np.sqrt(t["var"] + s["epsilon"]) + t["beta"]
            return y, state, channels
        if kind == "activation":
            return _act(s["activation"], x, s.get("alpha")), state, channels
        if kind == "reshape":
            assert x.size == s["vertices"] * s["channels"]
            return x, state, s["channels"]
        if kind == "upsample":
            X = x.reshape(s["from"], channels)  # vertex-major
            return (self.U @ X).ravel(), state, channels
        if kind == "cheb_conv":
            X = x.reshape(s["vertices"], s["in"])
            W = t["weight"]
            T_prev, T = X, self.L @ X
            y = T_prev @ W[0]
            if s["order"] > 1:
                y = y + T @ W[1]
            for k in range(2, s["order"]):
                T_prev, T = T, 2 * self.L @ T - T_prev
                y = y + T @ W[k]
            if s["bias"]:
                y = y + t["bias"]
            return _act(s["activation"], y, s.get("alpha")).ravel(), state, s["out"]
        raise ValueError(f"unknown layer {kind}")


def _quat(aa: np.ndarray) -> np.ndarray:
    """Unit quaternions (w first) of axis-angle rows; zero vectors give the identity."""
    angle = np.linalg.norm(aa, axis=-1, keepdims=True)
    safe = np.where(angle > 0, angle, 1.0)
    return np.concatenate([np.cos(angle / 2), np.where(angle > 0, np.sin(angle / 2) * aa / safe, 0.0)], axis=-1)


def _qmul(a, b):
    aw, av, bw, bv = a[..., :1], a[..., 1:], b[..., :1], b[..., 1:]
    return np.concatenate([aw * bw - np.sum(av * bv, -1, keepdims=True), aw * bv + bw * av + np.cross(av, bv)], axis=-1)


def _conj(q):
    return q * np.array([1.0, -1.0, -1.0, -1.0])


def research_angular_velocity(pose_prev, pose_now, count, dt):
    """FORMAT.md research_angular_velocity (unnormalized vec(dq), no sign fix)."""
    q1 = _quat(pose_prev.reshape(-1, 3)[:count])
    q2 = _quat(pose_now.reshape(-1, 3)[:count])
    dq = _qmul(q2, _conj(q1))
    vec = dq[:, 1:]
    a = 2 * np.arctan2(np.linalg.norm(vec, axis=1, keepdims=True), dq[:, :1])
    return (vec * a / dt).ravel()


def _rotation(aa):
    theta = np.linalg.norm(aa + 1e-8)
    k = aa / theta
    K = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + np.sin(theta) * K + (1 - np.cos(theta)) * K @ K


def correct_angular_velocity(pose_prev, pose_now, joints, dt):
    """FORMAT.md angular_velocity: rotation vector of q_n conj(q_{n-1}), w >= 0, per second."""
    p1, p2 = pose_prev.reshape(-1, 3)[joints], pose_now.reshape(-1, 3)[joints]
    dq = _qmul(_quat(p2), _conj(_quat(p1)))
    dq = np.where(dq[:, :1] < 0, -dq, dq)
    vec = dq[:, 1:]
    s = np.linalg.norm(vec, axis=1, keepdims=True)
    angle = 2 * np.arctan2(s, dq[:, :1])
    return np.where(s > 0, vec / np.where(s > 0, s, 1) * angle, 0.0).ravel() / dt


class Evaluator:
    """Streams frames through a dynamics file: ``step(pose, transl, betas)`` for feature input,
    ``step(x)`` for raw input. Returns ``(network_output, final_output)``, both ``None`` during a
    start-up frame that produces no output. ``features`` holds the last frame's features."""

    def __init__(self, path: str):
        with safe_open(str(path), framework="np") as f:
            meta = f.metadata()
            tensors = {k: f.get_tensor(k).astype(np.float64) if f.get_tensor(k).dtype.kind == "f" else f.get_tensor(k).astype(np.int64) for k in f.keys()}
        assert meta["format"] == "dsnet-dynamics" and meta["format_version"] == "1"
        self.meta = meta
        self.frame_rate = float(meta["frame_rate"])
        self.startup = meta["startup"]
        self.input = json.loads(meta["input"])
        self.body = json.loads(meta["body"]) if "body" in meta else None
        self.tensors = tensors

        def layers(part):
            out = []
            for i, spec in enumerate(json.loads(meta[part])):
                p = f"{part}.{i}."
                out.append(_Layer(spec, {k[len(p) :]: v for k, v in tensors.items() if k.startswith(p)}))
            return out

        self.network = layers("network")
        self.decoder = layers("decoder")
        self.reset()

    def reset(self):
        """Clear the history and the recurrent state."""
        self.history: List[tuple] = []
        self.frame = 0
        self.state = [layer.initial_state() for layer in self.network]
        self.features = None

    def _features(self, betas):
        dt0 = 1.0 / self.frame_rate
        (p2, t2), (p1, t1), (p0, t0) = self.history[-1], self.history[-2], self.history[-3]
        out = []
        for b in self.input["blocks"]:
            dt = b.get("dt", dt0)
            kind = b["type"]
            if kind == "research_angular_velocity":
                out.append(research_angular_velocity(p1, p2, b["joints"], dt))
            elif kind == "research_root_terms":
                d = t2 - t1
                out.append(np.concatenate([d / b["divisor"], 2 * d / b["divisor"] ** 2]))
            elif kind == "research_angular_acceleration":
                w2 = research_angular_velocity(p1, p2, b["joints"], dt)
                w1 = research_angular_velocity(p0, p1, b["joints"], dt)
                out.append((w2 - w1) / dt)
            elif kind == "pose_axis_angle":
                out.append(p2.reshape(-1, 3)[b["joints"]].ravel())
            elif kind == "pose_feature":
                P = p2.reshape(-1, 3)
                out.append(np.concatenate([(_rotation(P[j]) - np.eye(3)).ravel() for j in range(1, P.shape[0])]))
            elif kind == "betas":
                v = np.zeros(b["count"])
                v[: min(len(betas), b["count"])] = betas[: b["count"]]
                out.append(v)
            elif kind == "root_velocity":
                out.append((t2 - t1) / dt)
            elif kind == "root_acceleration":
                out.append((t2 - 2 * t1 + t0) / dt**2)
            elif kind == "angular_velocity":
                out.append(correct_angular_velocity(p1, p2, b["joints"], dt))
            elif kind == "angular_acceleration":
                w2 = correct_angular_velocity(p1, p2, b["joints"], dt)
                w1 = correct_angular_velocity(p0, p1, b["joints"], dt)
                out.append((w2 - w1) / dt)
            else:
                raise ValueError(f"unknown feature block {kind}")
        return np.concatenate(out)

    def run_network(self, x):
        """Normalize ``x`` and advance the network one frame."""
        if "input.mean" in self.tensors:
            x = (x - self.tensors["input.mean"]) / self.tensors["input.std"]
        channels = None
        for i, layer in enumerate(self.network):
            x, self.state[i], channels = layer.forward(x, self.state[i], channels)
        return x

    def decode(self, z):
        """Decoder (possibly empty) and output denormalization."""
        y, channels = z, None
        for layer in self.decoder:
            y, _, channels = layer.forward(y, None, channels)
        if "output.mean" in self.tensors:
            y = y * self.tensors["output.std"] + self.tensors["output.mean"]
        return y

    def step(self, pose_or_x, transl=None, betas=()):
        """One frame; see the class docstring."""
        if self.input["kind"] == "raw":
            x = np.asarray(pose_or_x, dtype=np.float64)
            assert x.shape == (self.input["width"],)
        else:
            frame = (np.asarray(pose_or_x, dtype=np.float64), np.asarray(transl, dtype=np.float64))
            if self.frame == 0 and self.startup == "repeat_first":
                self.history = [frame, frame]
            self.history.append(frame)
            self.history = self.history[-3:]
            self.frame += 1
            if len(self.history) < 3:  # research: frames 0 and 1 only fill the history
                return None, None
            x = self._features(np.asarray(betas, dtype=np.float64))
            self.features = x
        z = self.run_network(x)
        return z, self.decode(z)
