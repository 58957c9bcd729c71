"""Export trained sequence networks to libdsnet dynamics files (docs/FORMAT.md, section 2).

Command line::

    python -m dsnet.export research --state-dict S --graph G [--body B.body.safetensors]
                                    [--frame-rate 60] -o OUT.dsnet.safetensors
    python -m dsnet.export keras MODEL.keras [--frame-rate 60] -o OUT.dsnet.safetensors
    python -m dsnet.export torch --state-dict S [--order a,b] [--activation head=tanh]
                                 [--frame-rate 60] -o OUT.dsnet.safetensors

Every command takes ``--dtype f32|f16|bf16`` for the weight matrices (biases, normalization and
sparse operators stay F32). On failure the tool exits non-zero with one line on stderr.

Python API (no torch, no Keras needed):

* layer constructors :func:`dense`, :func:`lstm`, :func:`gru`, :func:`batch_norm`,
  :func:`activation`, :func:`reshape`, :func:`upsample`, :func:`cheb_conv` and
  :func:`scaled_laplacian`, assembled into a :class:`DynamicsModel` (validated, then
  :meth:`DynamicsModel.save` / :meth:`DynamicsModel.to_bytes`);
* :func:`from_torch_state_dict` for PyTorch LSTM/GRU/Linear/BatchNorm1d stacks given as a dict
  of numpy arrays (``{k: v.numpy() for k, v in model.state_dict().items()}``);
* :func:`from_research` for checkpoints of the DSNet research code (LSTM + CoMA decoder);
* :func:`from_keras` for Keras 3 ``.keras`` files (needs h5py).
"""

from __future__ import annotations

import io
import json
import math
import os
import re
import zipfile
from dataclasses import dataclass, field
from typing import Any, Dict, List, Mapping, Optional, Sequence, Tuple

import numpy as np

from ._format import (
    DYNAMICS_FORMAT,
    FORMAT_VERSION,
    WEIGHT_STORAGES,
    ArgumentParser,
    Csr,
    DsnetError,
    SafetensorsFile,
    Tensor,
    csr_from_coo,
    f32_tensor,
    i32_tensor,
    json_metadata,
    rest_shape_fingerprint,
    run_cli,
    serialize_safetensors,
    topology_fingerprint,
    topology_fingerprint_of_edges,
    unique_edges,
    weight_tensor,
    write_file_atomically,
)

#: Activation names of the format; those taking an ``alpha`` and its default.
ACTIVATIONS = ("linear", "relu", "leaky_relu", "elu", "tanh", "sigmoid")
_ALPHA_DEFAULTS = {"leaky_relu": 0.01, "elu": 1.0}

STARTUP_POLICIES = ("research", "repeat_first")

# --------------------------------------------------------------------------------------------
# Layers
# --------------------------------------------------------------------------------------------


@dataclass
class Layer:
    """One layer of the format: its JSON object and its tensors.

    ``weights`` names the tensors stored with the chosen weight storage (F32/F16/BF16); every
    other tensor is F32, or I32 for the sparse index tensors listed in ``indices``.
    """

    spec: Dict[str, Any]
    tensors: Dict[str, np.ndarray] = field(default_factory=dict)
    weights: Tuple[str, ...] = ()
    indices: Tuple[str, ...] = ()

    @property
    def kind(self) -> str:
        """The layer's ``type``."""
        return self.spec["type"]


def _activation_spec(name: str, alpha: Optional[float] = None) -> Dict[str, Any]:
    if name not in ACTIVATIONS:
        raise DsnetError(f"unsupported activation {name!r} (supported: {', '.join(ACTIVATIONS)})")
    spec: Dict[str, Any] = {"activation": name}
    if name in _ALPHA_DEFAULTS:
        spec["alpha"] = float(_ALPHA_DEFAULTS[name] if alpha is None else alpha)
    elif alpha is not None:
        raise DsnetError(f"activation {name} takes no alpha")
    return spec


def _matrix(a, name: str, ndim: int = 2) -> np.ndarray:
    m = np.asarray(a, dtype=np.float64)
    if m.ndim != ndim:
        raise DsnetError(f"{name}: expected {ndim}-D, got shape {list(m.shape)}")
    if not np.all(np.isfinite(m)):
        raise DsnetError(f"{name}: contains non-finite values")
    return m


def _vector(a, n: int, name: str) -> np.ndarray:
    v = _matrix(a, name, 1)
    if v.shape[0] != n:
        raise DsnetError(f"{name}: expected {n} values, got {v.shape[0]}")
    return v


def dense(weight, bias=None, activation_name: str = "linear", alpha: Optional[float] = None) -> Layer:
    """A dense layer ``y = act(W x + b)``; ``weight`` is [out, in] (PyTorch's layout)."""
    w = _matrix(weight, "dense weight")
    out, inp = w.shape
    spec = {"type": "dense", "in": inp, "out": out, "bias": bias is not None, **_activation_spec(activation_name, alpha)}
    tensors = {"weight": w}
    if bias is not None:
        tensors["bias"] = _vector(bias, out, "dense bias")
    return Layer(spec, tensors, weights=("weight",))


def lstm(weight_ih, weight_hh, bias_ih=None, bias_hh=None) -> Layer:
    """An LSTM layer with PyTorch's tensors and gate order (i, f, g, o); the biases are summed."""
    w_ih, w_hh = _matrix(weight_ih, "lstm weight_ih"), _matrix(weight_hh, "lstm weight_hh")
    hidden = w_hh.shape[1]
    if w_hh.shape != (4 * hidden, hidden) or w_ih.shape[0] != 4 * hidden:
        raise DsnetError(f"lstm: weight_ih {list(w_ih.shape)} / weight_hh {list(w_hh.shape)} are not [4H, in] / [4H, H]")
    bias = np.zeros(4 * hidden)
    for b, name in ((bias_ih, "bias_ih"), (bias_hh, "bias_hh")):
        if b is not None:
            bias = bias + _vector(b, 4 * hidden, f"lstm {name}")
    spec = {"type": "lstm", "in": w_ih.shape[1], "hidden": hidden}
    return Layer(spec, {"weight_ih": w_ih, "weight_hh": w_hh, "bias": bias}, weights=("weight_ih", "weight_hh"))


def gru(weight_ih, weight_hh, bias_ih=None, bias_hh=None) -> Layer:
    """A GRU layer with PyTorch's tensors, gate order (r, z, n) and semantics."""
    w_ih, w_hh = _matrix(weight_ih, "gru weight_ih"), _matrix(weight_hh, "gru weight_hh")
    hidden = w_hh.shape[1]
    if w_hh.shape != (3 * hidden, hidden) or w_ih.shape[0] != 3 * hidden:
        raise DsnetError(f"gru: weight_ih {list(w_ih.shape)} / weight_hh {list(w_hh.shape)} are not [3H, in] / [3H, H]")
    b_ih = np.zeros(3 * hidden) if bias_ih is None else _vector(bias_ih, 3 * hidden, "gru bias_ih")
    b_hh = np.zeros(3 * hidden) if bias_hh is None else _vector(bias_hh, 3 * hidden, "gru bias_hh")
    spec = {"type": "gru", "in": w_ih.shape[1], "hidden": hidden}
    return Layer(spec, {"weight_ih": w_ih, "weight_hh": w_hh, "bias_ih": b_ih, "bias_hh": b_hh}, weights=("weight_ih", "weight_hh"))


def batch_norm(gamma, beta, mean, var, epsilon: float) -> Layer:
    """Inference batch normalization ``gamma (x - mean) / sqrt(var + eps) + beta`` per feature."""
    g = _matrix(gamma, "batch_norm gamma", 1)
    n = g.shape[0]
    v = _vector(var, n, "batch_norm var")
    if not epsilon > 0 or np.any(v + epsilon <= 0):
        raise DsnetError("batch_norm: var + epsilon must be positive")
    tensors = {"gamma": g, "beta": _vector(beta, n, "batch_norm beta"), "mean": _vector(mean, n, "batch_norm mean"), "var": v}
    return Layer({"type": "batch_norm", "features": n, "epsilon": float(epsilon)}, tensors)


def activation(name: str, alpha: Optional[float] = None) -> Layer:
    """A stand-alone activation layer."""
    return Layer({"type": "activation", **_activation_spec(name, alpha)})


def reshape(vertices: int, channels: int) -> Layer:
    """Read the flat vector of width ``vertices * channels`` as [vertices, channels]."""
    return Layer({"type": "reshape", "vertices": int(vertices), "channels": int(channels)})


def _csr_tensors(csr: Csr, prefix: str = "") -> Dict[str, np.ndarray]:
    return {f"{prefix}indptr": csr.indptr, f"{prefix}indices": csr.indices, f"{prefix}values": csr.values}


def upsample(matrix: Csr) -> Layer:
    """Up-sampling ``x_fine = U x_coarse`` per channel; ``matrix`` is U [fine, coarse]."""
    fine, coarse = matrix.shape
    spec = {"type": "upsample", "from": int(coarse), "to": int(fine)}
    return Layer(spec, _csr_tensors(matrix), indices=("indptr", "indices"))


def scaled_laplacian(edges, num_vertices: int) -> Csr:
    """The research code's scaled Laplacian ``L~ = -D^-1/2 A D^-1/2`` as a [V, V] CSR.

    ``edges`` are undirected vertex pairs (any order and multiplicity; self-loops dropped) among
    vertices ``0..n-1``; ``num_vertices`` may exceed ``n``: the graph is then embedded in a larger
    operator whose other rows and columns are empty (the research code's last ChebConv).
    """
    e = unique_edges(edges)
    if e.size and (e.min() < 0 or e.max() >= num_vertices):
        raise DsnetError(f"graph: an edge refers to a vertex outside 0..{num_vertices - 1}")
    sym = np.concatenate([e, e[:, ::-1]]) if e.size else e
    degree = np.bincount(sym[:, 0], minlength=num_vertices).astype(np.float64) if e.size else np.zeros(num_vertices)
    rows, cols = (sym[:, 0], sym[:, 1]) if e.size else (np.zeros(0, np.int64), np.zeros(0, np.int64))
    values = -1.0 / np.sqrt(degree[rows] * degree[cols]) if e.size else np.zeros(0)
    return csr_from_coo(rows, cols, values, (num_vertices, num_vertices), "laplacian")


def cheb_conv(weight, laplacian: Csr, bias=None, activation_name: str = "linear", alpha: Optional[float] = None) -> Layer:
    """Chebyshev graph convolution of order K with ``weight`` [K, in, out] on ``laplacian`` L~."""
    w = _matrix(weight, "cheb_conv weight", 3)
    order, inp, out = w.shape
    vertices = laplacian.shape[0]
    if laplacian.shape != (vertices, vertices):
        raise DsnetError(f"cheb_conv: laplacian is {list(laplacian.shape)}, not square")
    spec = {"type": "cheb_conv", "vertices": int(vertices), "in": inp, "out": out, "order": order, "bias": bias is not None, **_activation_spec(activation_name, alpha)}
    tensors: Dict[str, np.ndarray] = {"weight": w}
    if bias is not None:
        tensors["bias"] = _vector(bias, out, "cheb_conv bias")
    tensors.update(_csr_tensors(laplacian, "laplacian."))
    return Layer(spec, tensors, weights=("weight",), indices=("laplacian.indptr", "laplacian.indices"))


def _layer_widths(layer: Layer, width: int, channels: Optional[int], where: str) -> Tuple[int, Optional[int]]:
    """Check that ``layer`` accepts a vector of ``width`` (``channels`` per vertex if known);
    return the output width and channels."""
    s, kind = layer.spec, layer.kind

    def need(expected: int) -> None:
        if width != expected:
            raise DsnetError(f"{where} ({kind}) expects width {expected}, gets {width}")

    if kind == "dense":
        need(s["in"])
        return s["out"], None
    if kind in ("lstm", "gru"):
        need(s["in"])
        return s["hidden"], None
    if kind == "batch_norm":
        need(s["features"])
        return width, channels
    if kind == "activation":
        return width, channels
    if kind == "reshape":
        need(s["vertices"] * s["channels"])
        return width, s["channels"]
    if kind == "upsample":
        if channels is None:
            raise DsnetError(f"{where} (upsample) needs a [vertices, channels] input; add a reshape before it")
        need(s["from"] * channels)
        return s["to"] * channels, channels
    if kind == "cheb_conv":
        need(s["vertices"] * s["in"])
        return s["vertices"] * s["out"], s["out"]
    raise DsnetError(f"{where}: unknown layer type {kind!r}")


def _format_rate(rate: float) -> str:
    if not (isinstance(rate, (int, float)) and math.isfinite(rate) and rate > 0):
        raise DsnetError(f"--frame-rate must be a positive number, got {rate!r}")
    return str(int(rate)) if float(rate).is_integer() else repr(float(rate))


# --------------------------------------------------------------------------------------------
# The whole file
# --------------------------------------------------------------------------------------------


@dataclass
class DynamicsModel:
    """A dynamics model as docs/FORMAT.md section 2 stores it.

    ``input`` is the ``input`` metadata object (``{"kind": "raw", "width": N}`` or
    ``{"kind": "features", "blocks": [...]}``); ``input_width`` is required for feature input
    (the blocks' total width, computed by the exporter that builds them).
    """

    input: Dict[str, Any]
    network: List[Layer]
    decoder: List[Layer] = field(default_factory=list)
    frame_rate: float = 60.0
    startup: str = "repeat_first"
    body: Optional[Dict[str, Any]] = None
    input_mean: Optional[np.ndarray] = None
    input_std: Optional[np.ndarray] = None
    output_mean: Optional[np.ndarray] = None
    output_std: Optional[np.ndarray] = None
    input_width: Optional[int] = None
    source: Optional[str] = None

    def validate(self) -> int:
        """Check every width along the chain; returns the output width."""
        if self.startup not in STARTUP_POLICIES:
            raise DsnetError(f"unknown start-up policy {self.startup!r}")
        _format_rate(self.frame_rate)
        if self.input.get("kind") == "raw":
            width = int(self.input["width"])
        elif self.input.get("kind") == "features":
            if self.input_width is None:
                raise DsnetError("feature input needs input_width")
            width = int(self.input_width)
        else:
            raise DsnetError(f"unknown input kind {self.input.get('kind')!r}")
        if not self.network:
            raise DsnetError("the network has no layers")
        for name, arr in (("input.mean", self.input_mean), ("input.std", self.input_std)):
            if arr is not None:
                _vector(np.ravel(arr), width, name)
        if self.input_std is not None and np.any(np.ravel(self.input_std) == 0):
            raise DsnetError("input.std contains zeros")
        channels: Optional[int] = None
        for i, layer in enumerate(self.network):
            width, channels = _layer_widths(layer, width, channels, f"network layer {i}")
        channels = None
        for i, layer in enumerate(self.decoder):
            width, channels = _layer_widths(layer, width, channels, f"decoder stage {i}")
        for name, arr in (("output.mean", self.output_mean), ("output.std", self.output_std)):
            if arr is not None:
                _vector(np.ravel(arr), width, name)
        if self.body is not None and self.decoder and width != 3 * int(self.body["num_vertices"]):
            raise DsnetError(f"the decoder's output width {width} is not 3 x {self.body['num_vertices']} body vertices")
        return width

    def tensors(self, storage: str = "f32") -> Dict[str, Tensor]:
        """The file's tensors in file order (weights in ``storage``, see WEIGHT_STORAGES)."""
        out: Dict[str, Tensor] = {}
        for name, arr in (("input.mean", self.input_mean), ("input.std", self.input_std), ("output.mean", self.output_mean), ("output.std", self.output_std)):
            if arr is not None:
                out[name] = f32_tensor(np.ravel(arr), name)
        for part, layers in (("network", self.network), ("decoder", self.decoder)):
            for i, layer in enumerate(layers):
                for tname, arr in layer.tensors.items():
                    full = f"{part}.{i}.{tname}"
                    if tname in layer.indices:
                        out[full] = i32_tensor(arr, full)
                    elif tname in layer.weights:
                        out[full] = weight_tensor(arr, storage, full)
                    else:
                        out[full] = f32_tensor(arr, full)
        return out

    def metadata(self) -> Dict[str, str]:
        """The file's ``__metadata__`` (all strings; JSON values key-sorted)."""
        meta = {
            "format": DYNAMICS_FORMAT,
            "format_version": FORMAT_VERSION,
            "frame_rate": _format_rate(self.frame_rate),
            "startup": self.startup,
            "input": json_metadata(self.input),
            "network": json_metadata([layer.spec for layer in self.network]),
            "decoder": json_metadata([layer.spec for layer in self.decoder]),
        }
        if self.body is not None:
            meta["body"] = json_metadata(self.body)
        if self.source:
            meta["source"] = self.source
        return meta

    def to_bytes(self, storage: str = "f32") -> bytes:
        """The serialized ``.dsnet.safetensors`` file (validated first)."""
        self.validate()
        return serialize_safetensors(self.tensors(storage), self.metadata())

    def save(self, path, storage: str = "f32") -> None:
        """Validate and write to ``path`` atomically."""
        write_file_atomically(path, self.to_bytes(storage))


# --------------------------------------------------------------------------------------------
# PyTorch state dicts (as numpy arrays)
# --------------------------------------------------------------------------------------------


def _require(sd: Mapping[str, Any], key: str, what: str) -> np.ndarray:
    if key not in sd:
        raise DsnetError(f"{what}: missing tensor {key}")
    return np.asarray(sd[key])


def _torch_modules(sd: Mapping[str, Any]) -> List[str]:
    """Module prefixes in the order the dict lists them (PyTorch: registration order)."""
    seen: Dict[str, None] = {}
    for key in sd:
        prefix = key.rsplit(".", 1)[0] if "." in key else ""
        seen.setdefault(prefix, None)
    return list(seen)


def torch_rnn_layers(sd: Mapping[str, Any], prefix: str) -> List[Layer]:
    """The layers of a PyTorch ``nn.LSTM``/``nn.GRU`` (unidirectional, batch_first or not) whose
    parameters are ``{prefix}.weight_ih_l{k}`` etc."""
    p = f"{prefix}." if prefix else ""
    if any(k.startswith(p) and k.endswith("_reverse") for k in sd):
        raise DsnetError(f"{prefix}: bidirectional recurrent layers cannot be streamed")
    if any(k.startswith(f"{p}weight_hr_l") for k in sd):
        raise DsnetError(f"{prefix}: LSTM with proj_size is not supported")
    layers: List[Layer] = []
    k = 0
    while f"{p}weight_ih_l{k}" in sd:
        w_ih = _require(sd, f"{p}weight_ih_l{k}", prefix)
        w_hh = _require(sd, f"{p}weight_hh_l{k}", prefix)
        b_ih = sd.get(f"{p}bias_ih_l{k}")
        b_hh = sd.get(f"{p}bias_hh_l{k}")
        if (b_ih is None) != (b_hh is None):
            raise DsnetError(f"{prefix}: missing tensor {p}bias_{'ih' if b_ih is None else 'hh'}_l{k}")
        hidden = w_hh.shape[1] if w_hh.ndim == 2 else -1
        if w_ih.ndim == 2 and w_ih.shape[0] == 4 * hidden:
            layers.append(lstm(w_ih, w_hh, b_ih, b_hh))
        elif w_ih.ndim == 2 and w_ih.shape[0] == 3 * hidden:
            layers.append(gru(w_ih, w_hh, b_ih, b_hh))
        else:
            raise DsnetError(f"{p}weight_ih_l{k} has shape {list(w_ih.shape)}: neither an LSTM (4H rows) nor a GRU (3H rows)")
        k += 1
    if not layers:
        raise DsnetError(f"{prefix}: missing tensor {p}weight_ih_l0")
    return layers


def from_torch_state_dict(
    state_dict: Mapping[str, Any],
    *,
    order: Optional[Sequence[str]] = None,
    activations: Optional[Mapping[str, str]] = None,
    batch_norm_epsilon: float = 1e-5,
    input_mean=None,
    input_std=None,
    output_mean=None,
    output_std=None,
    frame_rate: float = 60.0,
    source: Optional[str] = None,
) -> DynamicsModel:
    """A raw-input :class:`DynamicsModel` of a PyTorch stack of ``nn.LSTM``, ``nn.GRU``,
    ``nn.Linear`` and ``nn.BatchNorm1d`` modules, from its state_dict as numpy arrays.

    Modules run in ``order`` (module names, default: the dict's order, which for a PyTorch
    ``state_dict()`` is registration order; note that safetensors files sort their keys).
    ``activations`` maps a Linear module's name to its activation (default linear), e.g.
    ``{"head": "tanh"}``; an entry may also carry an alpha as ``"elu:0.5"``. The start-up policy
    is ``repeat_first`` (every frame produces an output; the state starts at zero).
    """
    sd = {k: np.asarray(v) for k, v in state_dict.items()}
    modules = list(order) if order is not None else _torch_modules(sd)
    activations = dict(activations or {})
    unknown = set(activations) - set(modules)
    if unknown:
        raise DsnetError(f"activation given for unknown module(s): {', '.join(sorted(unknown))}")
    layers: List[Layer] = []
    for m in modules:
        p = f"{m}." if m else ""
        if not any(k.startswith(p) for k in sd):
            raise DsnetError(f"module {m}: no tensors named {p}*")
        if f"{p}weight_ih_l0" in sd:
            layers.extend(torch_rnn_layers(sd, m))
        elif f"{p}running_mean" in sd:
            layers.append(batch_norm(_require(sd, f"{p}weight", m), _require(sd, f"{p}bias", m), sd[f"{p}running_mean"], _require(sd, f"{p}running_var", m), batch_norm_epsilon))
        elif f"{p}weight" in sd and np.ndim(sd[f"{p}weight"]) == 2:
            name, _, alpha = activations.get(m, "linear").partition(":")
            layers.append(dense(sd[f"{p}weight"], sd.get(f"{p}bias"), name, float(alpha) if alpha else None))
        else:
            raise DsnetError(f"module {m}: not an LSTM, GRU, Linear or BatchNorm1d (tensors {', '.join(sorted(k for k in sd if k.startswith(p)))})")
        if m in activations and layers[-1].kind != "dense":
            raise DsnetError(f"module {m}: only Linear modules take an activation")
    used = {k for m in modules for k in sd if k.startswith(f"{m}." if m else "")}
    left = sorted(set(sd) - used)
    if left:
        raise DsnetError(f"tensors of no exported module: {', '.join(left[:5])}{' ...' if len(left) > 5 else ''} (pass order=)")
    model = DynamicsModel(
        input={"kind": "raw", "width": layers[0].spec["in"] if "in" in layers[0].spec else layers[0].spec["features"]},
        network=layers,
        frame_rate=frame_rate,
        startup="repeat_first",
        input_mean=input_mean,
        input_std=input_std,
        output_mean=output_mean,
        output_std=output_std,
        source=source,
    )
    model.validate()
    return model


# --------------------------------------------------------------------------------------------
# The DSNet research code (LSTM + CoMA decoder)
# --------------------------------------------------------------------------------------------

#: Divisor of the research code's root terms (it divides by 60 whatever the frame rate).
RESEARCH_ROOT_DIVISOR = 60


def research_feature_blocks(num_joints: int, frame_rate: float) -> Tuple[List[Dict[str, Any]], int]:
    """The research code's input feature blocks for its first ``num_joints`` pose joints, and
    their total width (9 * num_joints + 6: 204 for 22 joints)."""
    dt = 1.0 / frame_rate
    blocks = [
        {"type": "research_angular_velocity", "joints": num_joints, "dt": dt},
        {"type": "research_root_terms", "divisor": RESEARCH_ROOT_DIVISOR},
        {"type": "research_angular_acceleration", "joints": num_joints, "dt": dt},
        {"type": "pose_axis_angle", "joints": list(range(num_joints))},
    ]
    return blocks, 9 * num_joints + 6


def _graph_edges(graph: SafetensorsFile, level: int) -> np.ndarray:
    a = graph.array(f"adjacency.{level}")
    if a.ndim != 2 or a.shape[0] != 2:
        raise DsnetError(f"{graph.label}: adjacency.{level} has shape {list(a.shape)}, expected [2, E]")
    return np.asarray(a, dtype=np.int64).T


def _graph_upsample(graph: SafetensorsFile, level: int, fine: int, coarse: int) -> Csr:
    name = f"upsample.{level}"
    idx = np.asarray(graph.array(f"{name}.indices"), dtype=np.int64)
    vals = graph.array(f"{name}.values")
    shape = tuple(int(s) for s in np.ravel(graph.array(f"{name}.shape")))
    if idx.ndim != 2 or idx.shape[0] != 2:
        raise DsnetError(f"{graph.label}: {name}.indices has shape {list(idx.shape)}, expected [2, nnz]")
    if shape != (fine, coarse):
        raise DsnetError(f"{graph.label}: {name}.shape is {list(shape)}, expected [{fine}, {coarse}] (levels {level} and {level + 1})")
    return csr_from_coo(idx[0], idx[1], vals, shape, f"{graph.label}: {name}")


def _graph_sizes(graph: SafetensorsFile) -> List[int]:
    """Vertex count of every level, from the up-sampling shapes (level 0 is the full mesh)."""
    levels = 0
    while f"adjacency.{levels}" in graph:
        levels += 1
    if levels < 2:
        raise DsnetError(f"{graph.label}: missing tensor adjacency.{levels}" if levels == 0 else f"{graph.label}: only one mesh level")
    sizes = []
    for l in range(levels - 1):
        shape = np.ravel(graph.array(f"upsample.{l}.shape"))
        if shape.size != 2:
            raise DsnetError(f"{graph.label}: upsample.{l}.shape must hold 2 numbers")
        if l == 0:
            sizes.append(int(shape[0]))
        elif int(shape[0]) != sizes[-1]:
            raise DsnetError(f"{graph.label}: upsample.{l}.shape {shape.tolist()} does not continue level {l} of {sizes[-1]} vertices")
        sizes.append(int(shape[1]))
    return sizes


def from_research(
    state_dict: Mapping[str, Any],
    graph: SafetensorsFile,
    *,
    body: Optional[SafetensorsFile] = None,
    frame_rate: float = 60.0,
    num_joints: int = 24,
    source: Optional[str] = None,
) -> DynamicsModel:
    """The :class:`DynamicsModel` of a DSNet research checkpoint.

    ``state_dict`` has the research code's names (``lstm.*``, ``feat_layer.*``, ``dec_lin.*``,
    ``cheb_dec.{i}.*``); ``graph`` holds ``adjacency.{l}``, ``upsample.{l}.*``, ``mean`` and
    ``std`` (see tests/fixtures/research_small.graph.safetensors). The decoder is, from the latent:
    ``dec_lin`` (relu), reshape to [V_coarsest, C], then for level l = L-1 .. 0 (coarse to fine):
    ``upsample.{l}`` and ``cheb_dec.{L-1-l}`` (relu, bias) on level l's graph; finally the last
    ``cheb_dec`` (no bias, linear) on the full mesh with the coarsest level's Laplacian embedded,
    which is the operator the research code gave it. ``body`` (a body file) adds the
    ``rest_shape`` fingerprint and must have the graph's mesh.
    """
    _format_rate(frame_rate)
    sd = {k: np.asarray(v) for k, v in state_dict.items()}
    what = "research state_dict"
    network = torch_rnn_layers(sd, "lstm")
    if any(layer.kind != "lstm" for layer in network):
        raise DsnetError(f"{what}: lstm.* is not an LSTM")
    network.append(dense(_require(sd, "feat_layer.weight", what), _require(sd, "feat_layer.bias", what)))
    in_width = network[0].spec["in"]
    if (in_width - 6) % 9 or in_width < 15:
        raise DsnetError(f"{what}: LSTM input width {in_width} is not 9 x joints + 6 (the research features)")
    feature_joints = (in_width - 6) // 9
    if feature_joints > num_joints:
        raise DsnetError(f"{what}: features use {feature_joints} joints, the body has {num_joints}")
    blocks, width = research_feature_blocks(feature_joints, frame_rate)

    sizes = _graph_sizes(graph)
    levels = len(sizes)
    num_cheb = 0
    while f"cheb_dec.{num_cheb}.weight" in sd:
        num_cheb += 1
    if num_cheb != levels:
        raise DsnetError(f"{what}: {levels} mesh levels need cheb_dec.0 .. cheb_dec.{levels - 1}, found {num_cheb} (missing tensor cheb_dec.{num_cheb}.weight)")
    dec_w = _require(sd, "dec_lin.weight", what)
    coarsest = sizes[-1]
    if dec_w.ndim != 2 or dec_w.shape[0] % coarsest:
        raise DsnetError(f"{what}: dec_lin.weight {list(dec_w.shape)} does not map to {coarsest} coarsest vertices")
    channels = dec_w.shape[0] // coarsest
    decoder = [dense(dec_w, _require(sd, "dec_lin.bias", what), "relu"), reshape(coarsest, channels)]
    for i, level in enumerate(range(levels - 2, -1, -1)):
        decoder.append(upsample(_graph_upsample(graph, level, sizes[level], sizes[level + 1])))
        lap = scaled_laplacian(_graph_edges(graph, level), sizes[level])
        decoder.append(cheb_conv(_require(sd, f"cheb_dec.{i}.weight", what), lap, _require(sd, f"cheb_dec.{i}.bias", what), "relu"))
    last = levels - 1
    if f"cheb_dec.{last}.bias" in sd:
        raise DsnetError(f"{what}: cheb_dec.{last} has a bias; the research code's last ChebConv has none")
    full = sizes[0]
    decoder.append(cheb_conv(sd[f"cheb_dec.{last}.weight"], scaled_laplacian(_graph_edges(graph, levels - 1), full)))

    mean, std = graph.array("mean"), graph.array("std")
    if mean.shape != (full, 3) or std.shape != (full, 3):
        raise DsnetError(f"{graph.label}: mean/std have shapes {list(mean.shape)}/{list(std.shape)}, expected [{full}, 3]")
    edges0 = _graph_edges(graph, 0)
    body_key: Dict[str, Any] = {"num_vertices": full, "num_joints": num_joints, "topology": topology_fingerprint_of_edges(edges0)}
    if body is not None:
        template = body.array("template")
        triangles = body.array("triangles")
        if template.shape[0] != full:
            raise DsnetError(f"{body.label}: the body has {template.shape[0]} vertices, the graph {full}")
        if topology_fingerprint(triangles) != body_key["topology"]:
            raise DsnetError(f"{body.label}: the body's triangle edges differ from the graph's adjacency.0")
        body_key["num_joints"] = len(json.loads(body.metadata.get("parents", "[]"))) or num_joints
        if feature_joints > body_key["num_joints"]:
            raise DsnetError(f"{what}: features use {feature_joints} joints, the body has {body_key['num_joints']}")
        body_key["rest_shape"] = rest_shape_fingerprint(template)
    model = DynamicsModel(
        input={"kind": "features", "blocks": blocks},
        network=network,
        decoder=decoder,
        frame_rate=frame_rate,
        startup="research",
        body=body_key,
        output_mean=mean.reshape(-1),
        output_std=std.reshape(-1),
        input_width=width,
        source=source,
    )
    model.validate()
    return model


# --------------------------------------------------------------------------------------------
# Keras 3 .keras files
# --------------------------------------------------------------------------------------------

_KERAS_SUPPORTED = ("InputLayer", "Dense", "LSTM", "GRU", "BatchNormalization", "Activation", "Dropout")


def _snake_case(name: str) -> str:
    """Keras' ``to_snake_case`` of a class name (``BatchNormalization`` -> ``batch_normalization``)."""
    s = re.sub(r"(.)([A-Z][a-z]+)", r"\1_\2", name)
    return re.sub(r"([a-z])([A-Z])", r"\1_\2", s).lower()


def _keras_activation(cfg: Dict[str, Any], key: str, where: str) -> Tuple[str, Optional[float]]:
    act = cfg.get(key, "linear")
    if isinstance(act, dict):  # a serialized function object
        act = act.get("config", act.get("class_name"))
    if act is None:
        act = "linear"
    if not isinstance(act, str) or act not in ACTIVATIONS:
        raise DsnetError(f"{where}: unsupported activation {act!r} (supported: {', '.join(ACTIVATIONS)})")
    # Keras' string activations use their defaults: leaky_relu's negative slope is 0.2, elu's 1.
    return act, {"leaky_relu": 0.2, "elu": 1.0}.get(act)


def _keras_vars(h5, path: str, count: int, where: str) -> List[np.ndarray]:
    if path not in h5:
        raise DsnetError(f"{where}: model.weights.h5 has no {path}")
    group = h5[path]
    out = []
    for i in range(count):
        if str(i) not in group:
            raise DsnetError(f"{where}: model.weights.h5 lacks {path}/{i}")
        out.append(np.asarray(group[str(i)][()], dtype=np.float64))
    return out


def _keras_chain(config: Dict[str, Any]) -> List[Dict[str, Any]]:
    """The layer configs of a Sequential model or of a Functional model that is a simple chain."""
    cls = config.get("class_name")
    inner = config.get("config", {})
    layers = inner.get("layers") if isinstance(inner, dict) else None
    if cls not in ("Sequential", "Functional", "Model") or not isinstance(layers, list):
        raise DsnetError(f"config.json: a {cls} model is not supported (only Sequential or a chain of layers)")
    if cls == "Sequential":
        return layers
    previous = None
    for layer in layers:
        sources = []
        for node in layer.get("inbound_nodes", []):
            for arg in node.get("args", []) if isinstance(node, dict) else []:
                if isinstance(arg, dict) and "keras_history" in arg.get("config", {}):
                    sources.append(arg["config"]["keras_history"][0])
        expected = [] if previous is None else [previous]
        if sources != expected:
            raise DsnetError(f"config.json: layer {layer.get('name')!r} does not follow {previous!r}; only chains of layers are supported")
        previous = layer.get("name")
    outputs = inner.get("output_layers") or [[previous, 0, 0]]
    if isinstance(outputs[0], str):
        outputs = [outputs]
    if len(outputs) != 1 or outputs[0][0] != previous:
        raise DsnetError(f"config.json: the model's output is not its last layer {previous!r}")
    return layers


def from_keras(path: str, *, frame_rate: float = 60.0) -> DynamicsModel:
    """The raw-input :class:`DynamicsModel` of a Keras 3 ``.keras`` file (a chain of InputLayer,
    Dense, LSTM, GRU (reset_after=True), BatchNormalization, Activation and Dropout layers).

    Weights are read from ``model.weights.h5`` by layer order and type
    (``layers/<snake-case class name>[_<n>]/vars/<i>``, recurrent cells under ``cell/vars``),
    cross-checked with the ``name`` attribute Keras writes on each ``vars`` group. Keras LSTM gates
    i, f, c, o are PyTorch's i, f, g, o; Keras GRU gates z, r, h are reordered to r, z, n; kernels
    are transposed to [out, in].
    """
    try:
        import h5py
    except ImportError:
        raise DsnetError("reading Keras files needs h5py (pip install h5py)") from None
    label = os.path.basename(path)
    try:
        with zipfile.ZipFile(path) as z:
            config = json.loads(z.read("config.json").decode("utf-8"))
            weights_bytes = z.read("model.weights.h5")
    except FileNotFoundError:
        raise DsnetError(f"cannot read {path}: No such file or directory") from None
    except KeyError as e:
        raise DsnetError(f"{label}: missing {e.args[0].split()[-1] if e.args else 'entry'} in the .keras archive") from None
    except (zipfile.BadZipFile, OSError, UnicodeDecodeError, ValueError) as e:
        raise DsnetError(f"{label}: not a .keras file ({e})") from None
    layers_cfg = _keras_chain(config)
    try:
        h5 = h5py.File(io.BytesIO(weights_bytes), "r")
    except OSError as e:
        raise DsnetError(f"{label}: model.weights.h5 is not an HDF5 file ({e})") from None
    with h5:
        return _keras_model(layers_cfg, h5, label, frame_rate)


def _keras_model(layers_cfg: List[Dict[str, Any]], h5, label: str, frame_rate: float) -> DynamicsModel:
    counts: Dict[str, int] = {}
    by_name = {}
    if "layers" in h5:
        for key in h5["layers"]:
            vars_group = h5["layers"][key].get("vars")
            if vars_group is not None and "name" in vars_group.attrs:
                by_name[str(vars_group.attrs["name"])] = f"layers/{key}"
    layers: List[Layer] = []
    input_width: Optional[int] = None
    for cfg_entry in layers_cfg:
        cls = cfg_entry.get("class_name")
        cfg = cfg_entry.get("config", {})
        name = cfg.get("name", cfg_entry.get("name", "?"))
        where = f"{label}: layer {name!r} ({cls})"
        if cls not in _KERAS_SUPPORTED:
            raise DsnetError(f"{where} is not supported (supported: {', '.join(_KERAS_SUPPORTED)})")
        snake = _snake_case(cls)
        n = counts.get(snake, 0)
        counts[snake] = n + 1
        group = f"layers/{snake}" if n == 0 else f"layers/{snake}_{n}"
        vars_attr = h5[group]["vars"].attrs.get("name") if group in h5 and "vars" in h5[group] else None
        if vars_attr is not None and str(vars_attr) != name:
            if name not in by_name:
                raise DsnetError(f"{where}: model.weights.h5 has no variables for it ({group} holds {vars_attr!r})")
            group = by_name[name]
        if cls == "InputLayer":
            shape = cfg.get("batch_shape") or cfg.get("batch_input_shape")
            if shape and shape[-1] is not None:
                input_width = int(shape[-1])
            continue
        if cls == "Dropout":
            continue  # identity at inference
        if cls == "Activation":
            act, alpha = _keras_activation(cfg, "activation", where)
            layers.append(activation(act, alpha))
            continue
        if cls == "Dense":
            act, alpha = _keras_activation(cfg, "activation", where)
            use_bias = cfg.get("use_bias", True)
            v = _keras_vars(h5, f"{group}/vars", 2 if use_bias else 1, where)
            if v[0].ndim != 2 or v[0].shape[1] != cfg.get("units", v[0].shape[1]):
                raise DsnetError(f"{where}: kernel has shape {list(v[0].shape)}, expected [in, {cfg.get('units')}]")
            layers.append(dense(v[0].T, v[1] if use_bias else None, act, alpha))
            continue
        if cls == "BatchNormalization":
            axis = cfg.get("axis", -1)
            if axis not in (-1, [-1], 2, [2]):
                raise DsnetError(f"{where}: only axis -1 (features) is supported, got {axis}")
            scale, center = cfg.get("scale", True), cfg.get("center", True)
            v = _keras_vars(h5, f"{group}/vars", int(scale) + int(center) + 2, where)
            i = 0
            gamma = v[i] if scale else None
            i += int(scale)
            beta = v[i] if center else None
            i += int(center)
            mean, var = v[i], v[i + 1]
            gamma = np.ones_like(mean) if gamma is None else gamma
            beta = np.zeros_like(mean) if beta is None else beta
            layers.append(batch_norm(gamma, beta, mean, var, float(cfg.get("epsilon", 1e-3))))
            continue
        # LSTM / GRU
        if cfg.get("go_backwards", False):
            raise DsnetError(f"{where}: go_backwards cannot be streamed")
        act, _ = _keras_activation(cfg, "activation", where)
        rec, _ = _keras_activation(cfg, "recurrent_activation", where)
        if (act, rec) != ("tanh", "sigmoid"):
            raise DsnetError(f"{where}: only activation tanh with recurrent_activation sigmoid is supported (got {act}, {rec})")
        use_bias = cfg.get("use_bias", True)
        if cls == "GRU" and not cfg.get("reset_after", True):
            raise DsnetError(f"{where}: reset_after=False is not supported (only reset_after=True, PyTorch's GRU)")
        v = _keras_vars(h5, f"{group}/cell/vars", 3 if use_bias else 2, where)
        kernel, recurrent = v[0], v[1]
        units = recurrent.shape[0]
        if cls == "LSTM":
            bias = v[2] if use_bias else np.zeros(4 * units)
            # Keras i, f, c, o is PyTorch's i, f, g, o: no reordering, only transposes.
            layers.append(lstm(kernel.T, recurrent.T, bias, None))
        else:
            bias = v[2] if use_bias else np.zeros((2, 3 * units))
            if bias.shape != (2, 3 * units):
                raise DsnetError(f"{where}: bias has shape {list(bias.shape)}, expected [2, {3 * units}]")
            order = np.concatenate([np.arange(units, 2 * units), np.arange(units), np.arange(2 * units, 3 * units)])  # z,r,h -> r,z,n
            layers.append(gru(kernel.T[order], recurrent.T[order], bias[0][order], bias[1][order]))
    if not layers:
        raise DsnetError(f"{label}: the model has no layers with weights")
    first = layers[0].spec
    width = first.get("in", first.get("features"))
    if width is None:
        width = input_width
    if width is None:
        raise DsnetError(f"{label}: cannot tell the input width")
    if input_width is not None and input_width != width:
        raise DsnetError(f"{label}: the input layer has width {input_width}, the first layer expects {width}")
    model = DynamicsModel(input={"kind": "raw", "width": int(width)}, network=layers, frame_rate=frame_rate, startup="repeat_first", source=label)
    model.validate()
    return model


# --------------------------------------------------------------------------------------------
# Command line
# --------------------------------------------------------------------------------------------


def load_state_dict(path: str) -> Dict[str, np.ndarray]:
    """A state_dict saved as safetensors (``safetensors.torch.save_file(model.state_dict(), ...)``)
    as numpy arrays."""
    f = SafetensorsFile.open(path)
    return {name: np.array(f.array(name)) for name in f.names()}


def _parser() -> ArgumentParser:
    parser = ArgumentParser(prog="python -m dsnet.export", description="Export trained networks to libdsnet dynamics files.")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=ArgumentParser)
    sub.required = True

    def common(p):
        p.add_argument("-o", "--output", required=True, metavar="OUT", help="output .dsnet.safetensors")
        p.add_argument("--frame-rate", type=float, default=60.0, help="frames per second the model was trained at (default 60)")
        p.add_argument("--dtype", choices=sorted(WEIGHT_STORAGES), default="f32", help="storage of the weight matrices (default f32)")

    r = sub.add_parser("research", help="a DSNet research-code checkpoint (LSTM + CoMA decoder)")
    r.add_argument("--state-dict", required=True, metavar="S", help="state_dict as safetensors, research code names")
    r.add_argument("--graph", required=True, metavar="G", help="mesh hierarchy and output normalization (safetensors)")
    r.add_argument("--body", metavar="B", help="the .body.safetensors the model was trained for (adds its rest-shape fingerprint)")
    common(r)
    k = sub.add_parser("keras", help="a Keras 3 .keras model (Dense, LSTM, GRU, BatchNormalization)")
    k.add_argument("model", metavar="MODEL.keras")
    common(k)
    t = sub.add_parser("torch", help="a PyTorch LSTM/GRU/Linear/BatchNorm1d stack saved as a safetensors state_dict")
    t.add_argument("--state-dict", required=True, metavar="S")
    t.add_argument("--order", help="comma-separated module names in forward order (default: the file's key order)")
    t.add_argument("--activation", action="append", default=[], metavar="MODULE=ACT", help="activation of a Linear module (repeatable)")
    t.add_argument("--batch-norm-epsilon", type=float, default=1e-5)
    common(t)
    return parser


def _main(argv: Optional[Sequence[str]]) -> None:
    args = _parser().parse_args(argv)
    if args.command == "research":
        graph = SafetensorsFile.open(args.graph)
        body = SafetensorsFile.open(args.body) if args.body else None
        model = from_research(load_state_dict(args.state_dict), graph, body=body, frame_rate=args.frame_rate, source=os.path.basename(args.state_dict))
    elif args.command == "keras":
        model = from_keras(args.model, frame_rate=args.frame_rate)
    else:
        acts = {}
        for item in args.activation:
            module, sep, act = item.partition("=")
            if not sep:
                raise DsnetError(f"--activation {item!r}: expected MODULE=ACTIVATION")
            acts[module] = act
        order = [m for m in args.order.split(",") if m] if args.order else None
        model = from_torch_state_dict(load_state_dict(args.state_dict), order=order, activations=acts, batch_norm_epsilon=args.batch_norm_epsilon, frame_rate=args.frame_rate, source=os.path.basename(args.state_dict))
    model.save(args.output, args.dtype)


def main(argv: Optional[Sequence[str]] = None) -> int:
    """Command-line entry point; returns the exit status."""
    return run_cli(_main, argv, "dsnet.export")


if __name__ == "__main__":
    raise SystemExit(main())
