"""Tests of ``dsnet.export`` (docs/FORMAT.md section 2).

Every exported file is run by ``reference_eval.Evaluator``, a float64 numpy interpreter of the
format that shares no code with the exporter, and compared with the golden outputs of the
independent references (the research code, torch, Keras).

Tolerances (float64 evaluation of float32-stored weights):

* research features: 1e-5 of each block's largest magnitude (the research code computed them in
  float32; measured up to 2.6e-6 on the accelerations);
* latents: 1e-5 absolute (measured 6.9e-7); offsets, vertices and joints: 1e-5 m (measured 6e-10 m
  for offsets, 1.1e-7 m for vertices, 3.5e-8 m for joints);
* Keras outputs: 1e-5 absolute: the reference itself ran in float32, so it carries ~1e-7 of
  rounding per layer (measured 2.6e-7 for keras_small, 7e-8 for keras_gru_small);
* torch_gru_small: 1e-5 absolute (float64 reference; measured 1.3e-8, the f32 weight rounding).
"""

from __future__ import annotations

import json
import zipfile

import numpy as np
import pytest
from safetensors.numpy import save_file

from dsnet_testutil import FIXTURES, assert_one_line_failure, blocked_modules_dir, load_cases, numpy_smpl, read, run_module
from reference_eval import Evaluator
from dsnet import export
from dsnet._format import DsnetError, SafetensorsFile, fnv1a64

RESEARCH_BLOCKS = {"angular_velocity": (0, 66), "root_terms": (66, 72), "angular_acceleration": (72, 138), "pose": (138, 204)}


@pytest.fixture(scope="module")
def blocked(tmp_path_factory):
    """Import blockers: exporting must need neither torch nor scipy nor chumpy."""
    return blocked_modules_dir(tmp_path_factory.mktemp("block"))


def _export(tmp_path, blocked, *args, out="out.dsnet.safetensors"):
    path = tmp_path / out
    result = run_module("dsnet.export", [*args, "-o", path], blocked)
    return result, path


def _ok(tmp_path, blocked, *args, out="out.dsnet.safetensors"):
    result, path = _export(tmp_path, blocked, *args, out=out)
    assert result.returncode == 0, result.stderr
    assert result.stderr == ""
    return path


def _research_args(**over):
    args = {
        "--state-dict": FIXTURES / "research_small.state_dict.safetensors",
        "--graph": FIXTURES / "research_small.graph.safetensors",
        "--body": FIXTURES / "research_small.body.safetensors",
    }
    args.update(over)
    out = ["research"]
    for k, v in args.items():
        if v is not None:
            out += [k, v]
    return out


def _stream_research(path, cases):
    ev = Evaluator(path)
    feats, lats, offs = [], [], []
    for n in range(cases["poses"].shape[0]):
        z, y = ev.step(cases["poses"][n], cases["transl"][n])
        if n < 2:  # research start-up: frames 0 and 1 only fill the history
            assert z is None and y is None
            continue
        feats.append(ev.features)
        lats.append(z)
        offs.append(y.reshape(-1, 3))
    return np.array(feats), np.array(lats), np.array(offs)


@pytest.fixture(scope="module")
def research_cases():
    return load_cases(FIXTURES / "research_small.cases.safetensors")


def test_research_parity_through_exporter_and_converter(tmp_path, blocked, research_cases):
    """All 38 frames, streamed one at a time with the state carried from frame 2."""
    path = _ok(tmp_path, blocked, *_research_args())
    c = research_cases
    feats, lats, offs = _stream_research(path, c)
    assert feats.shape == c["features"].shape == (38, 204)
    for name, (a, b) in RESEARCH_BLOCKS.items():
        scale = np.abs(c["features"][:, a:b]).max()
        assert np.abs(feats[:, a:b] - c["features"][:, a:b]).max() <= 1e-5 * scale, name
    assert np.abs(lats - c["latents"]).max() <= 1e-5
    assert np.abs(offs - c["offsets"]).max() <= 1e-5
    body = read(FIXTURES / "research_small.body.safetensors")  # written by the converter
    for i in range(38):
        verts, joints = numpy_smpl(body, c["betas"], c["poses"][i + 2], c["transl"][i + 2], offs[i])
        assert np.abs(verts - c["vertices"][i]).max() <= 1e-5
        assert np.abs(joints - c["joints"][i]).max() <= 1e-5


def test_research_metadata(tmp_path, blocked):
    f = read(_ok(tmp_path, blocked, *_research_args()))
    m = f.metadata
    assert (m["format"], m["format_version"], m["startup"], m["frame_rate"]) == ("dsnet-dynamics", "1", "research", "60")
    blocks = json.loads(m["input"])["blocks"]
    assert [b["type"] for b in blocks] == ["research_angular_velocity", "research_root_terms", "research_angular_acceleration", "pose_axis_angle"]
    assert blocks[0]["joints"] == 22 and blocks[0]["dt"] == 1 / 60 and blocks[1]["divisor"] == 60
    assert blocks[3]["joints"] == list(range(22))
    assert [layer["type"] for layer in json.loads(m["network"])] == ["lstm", "lstm", "dense"]
    decoder = json.loads(m["decoder"])
    assert [d["type"] for d in decoder] == ["dense", "reshape"] + ["upsample", "cheb_conv"] * 3 + ["cheb_conv"]
    convs = [d for d in decoder if d["type"] == "cheb_conv"]
    assert [(d["vertices"], d["in"], d["out"], d["bias"], d["activation"]) for d in convs] == [
        (40, 32, 32, True, "relu"),
        (150, 32, 16, True, "relu"),
        (572, 16, 16, True, "relu"),
        (572, 16, 3, False, "linear"),
    ]
    # The last operator is the coarsest graph (12 vertices) embedded in the 572-vertex mesh.
    last = len(decoder) - 1
    indptr = f.array(f"decoder.{last}.laplacian.indptr")
    assert np.all(indptr[13:] == indptr[-1]) and f.array(f"decoder.{last}.laplacian.indices").max() < 12
    assert all(f.dtypes[n] in ("F32", "I32") for n in f.names())  # float64 inputs stored as F32
    # Body fingerprints, recomputed here from the converted body's tensors.
    body_meta = json.loads(m["body"])
    body = read(FIXTURES / "research_small.body.safetensors")
    tris = body.array("triangles").astype(np.int64)
    e = np.concatenate([tris[:, [0, 1]], tris[:, [1, 2]], tris[:, [2, 0]]])
    e = np.unique(np.sort(e, axis=1), axis=0)
    assert body_meta["topology"] == f"{fnv1a64(e.astype('<u4').tobytes()):016x}"
    assert body_meta["rest_shape"] == f"{fnv1a64(body.raw('template').tobytes()):016x}"
    assert (body_meta["num_vertices"], body_meta["num_joints"]) == (572, 24)


def test_fnv1a_known_values():
    assert fnv1a64(b"") == 0xCBF29CE484222325
    assert fnv1a64(b"a") == 0xAF63DC4C8601EC8C
    assert fnv1a64(b"foobar") == 0x85944171F73967E8


def test_research_without_body_has_topology_only(tmp_path, blocked):
    f = read(_ok(tmp_path, blocked, *_research_args(**{"--body": None})))
    body = json.loads(f.metadata["body"])
    assert "rest_shape" not in body and body["num_vertices"] == 572 and body["num_joints"] == 24


def test_research_last_operator_matters(research_cases, tmp_path):
    """The parity test can fail: giving the last ChebConv the full mesh's Laplacian (the "obvious"
    operator) instead of the checkpoint's embedded coarsest one moves the offsets far beyond 1e-5."""
    sd = export.load_state_dict(FIXTURES / "research_small.state_dict.safetensors")
    graph = SafetensorsFile.open(FIXTURES / "research_small.graph.safetensors")
    model = export.from_research(sd, graph)
    edges0 = graph.array("adjacency.0").T
    model.decoder[-1] = export.cheb_conv(sd["cheb_dec.3.weight"], export.scaled_laplacian(edges0, 572))
    path = tmp_path / "wrong.dsnet.safetensors"
    model.save(path)
    _, _, offs = _stream_research(path, research_cases)
    assert np.abs(offs - research_cases["offsets"]).max() > 1e-4


def test_research_frame_rate_is_recorded(tmp_path, blocked):
    f = read(_ok(tmp_path, blocked, *_research_args(), "--frame-rate", "30"))
    assert f.metadata["frame_rate"] == "30"
    blocks = json.loads(f.metadata["input"])["blocks"]
    assert blocks[0]["dt"] == 1 / 30 and blocks[2]["dt"] == 1 / 30 and blocks[1]["divisor"] == 60


@pytest.mark.parametrize("dtype, tag", [("f16", "F16"), ("bf16", "BF16")])
def test_reduced_precision_weights(tmp_path, blocked, dtype, tag):
    ref = read(_ok(tmp_path, blocked, *_research_args(), out="ref.dsnet.safetensors"))
    f = read(_ok(tmp_path, blocked, *_research_args(), "--dtype", dtype))
    rel = 2.0**-11 if dtype == "f16" else 2.0**-8
    for name in ref.names():
        leaf = name.rsplit(".", 1)[-1]
        if leaf in ("weight", "weight_ih", "weight_hh"):
            assert f.dtypes[name] == tag, name
            x, y = ref.array(name).astype(np.float64), f.array(name).astype(np.float64)
            assert np.all(np.abs(y - x) <= rel * np.abs(x) + (2.0**-25 if dtype == "f16" else 0)), name
        else:  # biases, normalization, sparse operators stay exact
            assert f.dtypes[name] == ref.dtypes[name] and np.array_equal(f.raw(name), ref.raw(name)), name


def _sequence_error(path, cases):
    ev = Evaluator(path)
    worst = 0.0
    for s in range(cases["inputs"].shape[0]):
        ev.reset()  # state zero for each sequence
        for n in range(cases["inputs"].shape[1]):
            z, y = ev.step(cases["inputs"][s, n])
            assert np.array_equal(z, y)  # no decoder, no normalization
            worst = max(worst, np.abs(y - cases["outputs"][s, n]).max())
    return worst


@pytest.mark.parametrize("name", ["keras_small", "keras_gru_small"])
def test_keras_parity(tmp_path, blocked, name):
    path = _ok(tmp_path, blocked, "keras", FIXTURES / f"{name}.keras")
    f = read(path)
    assert json.loads(f.metadata["input"]) == {"kind": "raw", "width": json.loads((FIXTURES / f"{name}.json").read_text())["input"]}
    assert "body" not in f.metadata and json.loads(f.metadata["decoder"]) == []
    assert f.metadata["startup"] == "repeat_first"
    assert _sequence_error(path, load_cases(FIXTURES / f"{name}.cases.safetensors")) <= 1e-5


def test_keras_layers_and_weights_by_name(tmp_path, blocked):
    """The h5 order-and-type mapping agrees with Keras' own variable paths
    (keras_small.weights.safetensors), including the LSTM gate order and transposes."""
    f = read(_ok(tmp_path, blocked, "keras", FIXTURES / "keras_small.keras"))
    w = SafetensorsFile.open(FIXTURES / "keras_small.weights.safetensors")
    net = json.loads(f.metadata["network"])
    assert [(layer["type"], layer.get("activation")) for layer in net] == [("dense", "linear"), ("lstm", None), ("batch_norm", None), ("dense", "tanh"), ("dense", "linear")]
    assert net[2]["epsilon"] == pytest.approx(1e-3)
    assert np.array_equal(f.array("network.0.weight"), w.array("dense_in/kernel").T)
    assert np.array_equal(f.array("network.1.weight_ih"), w.array("lstm/lstm_cell/kernel").T)
    assert np.array_equal(f.array("network.1.weight_hh"), w.array("lstm/lstm_cell/recurrent_kernel").T)
    assert np.array_equal(f.array("network.1.bias"), w.array("lstm/lstm_cell/bias"))
    assert np.array_equal(f.array("network.2.var"), w.array("bn/moving_variance"))
    assert np.array_equal(f.array("network.4.weight"), w.array("latent/kernel").T)


def _modified_keras(tmp_path, source, edit_config=None, edit_h5=None, name="mod.keras"):
    """A copy of a .keras file with its config.json and/or model.weights.h5 edited."""
    import h5py

    with zipfile.ZipFile(FIXTURES / source) as z:
        files = {n: z.read(n) for n in z.namelist()}
    if edit_config:
        config = json.loads(files["config.json"])
        edit_config(config)
        files["config.json"] = json.dumps(config).encode()
    if edit_h5:
        h5_path = tmp_path / "weights.h5"
        h5_path.write_bytes(files["model.weights.h5"])
        with h5py.File(h5_path, "r+") as h5:
            edit_h5(h5)
        files["model.weights.h5"] = h5_path.read_bytes()
    out = tmp_path / name
    with zipfile.ZipFile(out, "w") as z:
        for n, data in files.items():
            z.writestr(n, data)
    return out


def _layer(config, name):
    return next(layer for layer in config["config"]["layers"] if layer["config"].get("name") == name)


def test_keras_mapping_by_order_without_name_attributes(tmp_path, blocked):
    """Files without the vars groups' ``name`` attribute map by layer order and type alone."""

    def strip(h5):
        for key in h5["layers"]:
            for sub in ("vars", "cell/vars"):
                if sub in h5["layers"][key]:
                    h5["layers"][key][sub].attrs.pop("name", None)

    path = _modified_keras(tmp_path, "keras_small.keras", edit_h5=strip)
    out = _ok(tmp_path, blocked, "keras", path)
    assert _sequence_error(out, load_cases(FIXTURES / "keras_small.cases.safetensors")) <= 1e-5


def test_keras_unsupported_layer_is_named(tmp_path, blocked):
    def conv(config):
        _layer(config, "dense_mid")["class_name"] = "Conv1D"

    r, out = _export(tmp_path, blocked, "keras", _modified_keras(tmp_path, "keras_small.keras", conv))
    assert_one_line_failure(r, "'dense_mid'", "Conv1D", "not supported")
    assert not out.exists()


@pytest.mark.parametrize(
    "layer, key, value, needles",
    [
        ("gru", "reset_after", False, ["'gru'", "reset_after=False"]),
        ("gru", "recurrent_activation", "hard_sigmoid", ["'gru'", "hard_sigmoid"]),
        ("gru", "go_backwards", True, ["'gru'", "go_backwards"]),
        ("latent", "activation", "softmax", ["'latent'", "softmax"]),
    ],
)
def test_keras_unsupported_options_are_refused(tmp_path, blocked, layer, key, value, needles):
    def edit(config):
        _layer(config, layer)["config"][key] = value

    r, _ = _export(tmp_path, blocked, "keras", _modified_keras(tmp_path, "keras_gru_small.keras", edit))
    assert_one_line_failure(r, *needles)


def test_keras_not_a_chain_is_refused(tmp_path, blocked):
    def branch(config):
        _layer(config, "latent")["inbound_nodes"][0]["args"][0]["config"]["keras_history"][0] = "dense_in"

    r, _ = _export(tmp_path, blocked, "keras", _modified_keras(tmp_path, "keras_gru_small.keras", branch))
    assert_one_line_failure(r, "'latent'", "chain")


def test_torch_gru_through_numpy_dict_api(tmp_path):
    """The numpy-dict API (what ``{k: v.numpy() for k, v in sd.items()}`` gives), no torch."""
    f = SafetensorsFile.open(FIXTURES / "torch_gru_small.state_dict.safetensors")
    # A PyTorch state_dict lists modules in registration order: gru then head.
    sd = {k: np.array(f.array(k)) for k in sorted(f.names(), key=lambda k: (not k.startswith("gru"), k))}
    model = export.from_torch_state_dict(sd)
    assert [layer.kind for layer in model.network] == ["gru", "gru", "dense"]
    path = tmp_path / "gru.dsnet.safetensors"
    model.save(path)
    assert _sequence_error(path, load_cases(FIXTURES / "torch_gru_small.cases.safetensors")) <= 1e-5


def test_torch_cli(tmp_path, blocked):
    path = _ok(tmp_path, blocked, "torch", "--state-dict", FIXTURES / "torch_gru_small.state_dict.safetensors", "--order", "gru,head")
    assert path.read_bytes() == (FIXTURES / "torch_gru_small.dsnet.safetensors").read_bytes()
    r, _ = _export(tmp_path, blocked, "torch", "--state-dict", FIXTURES / "torch_gru_small.state_dict.safetensors", "--order", "gru", out="x.dsnet.safetensors")
    assert_one_line_failure(r, "head.bias")


def test_torch_api_lstm_and_activation_and_errors():
    rng = np.random.default_rng(0)
    sd = {
        "rnn.weight_ih_l0": rng.normal(size=(16, 5)),
        "rnn.weight_hh_l0": rng.normal(size=(16, 4)),
        "rnn.bias_ih_l0": rng.normal(size=16),
        "rnn.bias_hh_l0": rng.normal(size=16),
        "head.weight": rng.normal(size=(3, 4)),
        "head.bias": rng.normal(size=3),
    }
    model = export.from_torch_state_dict(sd, activations={"head": "elu:0.5"})
    assert model.network[0].spec == {"type": "lstm", "in": 5, "hidden": 4}
    assert np.allclose(model.network[0].tensors["bias"], sd["rnn.bias_ih_l0"] + sd["rnn.bias_hh_l0"])
    assert model.network[1].spec["activation"] == "elu" and model.network[1].spec["alpha"] == 0.5
    with pytest.raises(DsnetError, match="rnn.bias_hh_l0"):
        export.from_torch_state_dict({k: v for k, v in sd.items() if k != "rnn.bias_hh_l0"})
    with pytest.raises(DsnetError, match="network layer 1 .dense. expects width 3, gets 4"):
        export.from_torch_state_dict({**sd, "head.weight": rng.normal(size=(3, 3))})
    with pytest.raises(DsnetError, match="bidirectional"):
        export.from_torch_state_dict({**sd, "rnn.weight_ih_l0_reverse": sd["rnn.weight_ih_l0"]})


def _research_inputs_without(tmp_path, drop_state=(), drop_graph=()):
    out = {}
    for kind, name, drop in (("--state-dict", "research_small.state_dict.safetensors", drop_state), ("--graph", "research_small.graph.safetensors", drop_graph)):
        f = SafetensorsFile.open(FIXTURES / name)
        path = tmp_path / f"cut_{name}"
        save_file({k: np.ascontiguousarray(f.array(k)) for k in f.names() if k not in drop}, str(path))
        out[kind] = path
    return out


@pytest.mark.parametrize(
    "drop_state, drop_graph, needles",
    [
        (["cheb_dec.2.bias"], [], ["missing tensor cheb_dec.2.bias"]),
        (["lstm.weight_hh_l1"], [], ["missing tensor lstm.weight_hh_l1"]),
        (["feat_layer.weight"], [], ["missing tensor feat_layer.weight"]),
        (["dec_lin.bias"], [], ["missing tensor dec_lin.bias"]),
        (["cheb_dec.3.weight"], [], ["cheb_dec.3.weight"]),
        ([], ["upsample.1.values"], ["missing tensor upsample.1.values"]),
        ([], ["mean"], ["missing tensor mean"]),
    ],
)
def test_research_missing_tensors_are_named(tmp_path, blocked, drop_state, drop_graph, needles):
    inputs = _research_inputs_without(tmp_path, drop_state, drop_graph)
    r, out = _export(tmp_path, blocked, *_research_args(**inputs))
    assert_one_line_failure(r, *needles)
    assert not out.exists()


def test_research_body_must_match_the_graph(tmp_path, blocked):
    from dsnet import convert

    with np.load(FIXTURES / "research_small.body.npz") as z:
        arrays = {k: z[k] for k in z.files}
    arrays["f"] = arrays["f"].copy()
    arrays["f"][0] = arrays["f"][0][[0, 2, 1]]  # same edges: accepted
    same = tmp_path / "same.body.safetensors"
    same.write_bytes(convert.build_body(arrays).to_bytes())
    _ok(tmp_path, blocked, *_research_args(**{"--body": same}))
    arrays["f"][0, 2] = (arrays["f"][0, 2] + 100) % 572  # a different edge set
    other = tmp_path / "other.body.safetensors"
    other.write_bytes(convert.build_body(arrays).to_bytes())
    r, _ = _export(tmp_path, blocked, *_research_args(**{"--body": other}), out="x.dsnet.safetensors")
    assert_one_line_failure(r, "other.body.safetensors", "adjacency.0")


def test_usage_and_file_errors_are_one_line(tmp_path, blocked):
    assert_one_line_failure(run_module("dsnet.export", [], blocked), "COMMAND")
    r, _ = _export(tmp_path, blocked, "keras", tmp_path / "nope.keras")
    assert_one_line_failure(r, "nope.keras")
    garbage = tmp_path / "garbage.keras"
    garbage.write_bytes(b"\0" * 100)
    r, _ = _export(tmp_path, blocked, "keras", garbage)
    assert_one_line_failure(r, "garbage.keras")
    r, _ = _export(tmp_path, blocked, *_research_args(**{"--graph": FIXTURES / "research_small.json"}))
    assert_one_line_failure(r, "research_small.json", "not a safetensors file")
    r, _ = _export(tmp_path, blocked, *_research_args(), "--frame-rate", "0")
    assert_one_line_failure(r, "--frame-rate")


def test_builder_checks_widths_and_sizes():
    lap = export.scaled_laplacian(np.array([[0, 1], [1, 2]]), 3)
    assert np.allclose(lap.to_dense(), -np.array([[0, 1, 0], [1, 0, 1], [0, 1, 0]]) / np.sqrt(np.outer([1, 2, 1], [1, 2, 1])))
    model = export.DynamicsModel(
        input={"kind": "raw", "width": 4},
        network=[export.dense(np.ones((6, 4)))],
        decoder=[export.reshape(3, 2), export.cheb_conv(np.ones((2, 2, 3)), lap)],
    )
    assert model.validate() == 9
    model.decoder = [export.cheb_conv(np.ones((2, 2, 3)), lap)]  # fine: cheb_conv reads [V, in]
    assert model.validate() == 9
    model.decoder = [export.upsample(lap)]
    with pytest.raises(DsnetError, match="reshape"):
        model.validate()
    model.decoder = [export.reshape(2, 3)]
    model.network.append(export.dense(np.ones((2, 5))))
    with pytest.raises(DsnetError, match="network layer 1 .dense. expects width 5, gets 6"):
        model.validate()
