"""DSNet trained on the soft-tissue simulation (docs/TRAINING.md): the stored trained demo model
(src/demo/trained_z8.dsnet.safetensors, embedded as dynamics="demo") against the simulation on a stored held-out clip,
within a bound derived from the quality table and well under predicting no dynamics; the Python
mesh-hierarchy builder against the Rust builder's operators stored in that file; posed meshes
back to rest-pose offsets; PC2 reading; and, when torch is installed (not a CI dependency), a
tiny training run whose export libdsnet reproduces to 1e-5 m.
"""

from __future__ import annotations

import struct
import sys
from pathlib import Path

import numpy as np
import pytest

PYTHON_DIR = Path(__file__).resolve().parents[1]  # bindings/python
sys.path.insert(0, str(PYTHON_DIR))

import dsnet  # noqa: E402
from dsnet import hierarchy, simulate, train  # noqa: E402
from dsnet_testutil import FIXTURES, skip_without_library  # noqa: E402

pytestmark = skip_without_library()

TRAINED = FIXTURES.parent.parent / "src" / "demo" / "trained_z8.dsnet.safetensors"
CLIP = FIXTURES / "sim_heldout_clip.npz"
#: Bounds on the clip (the first 2 s of held-out motion 2_001, hops; re-simulated here): the
#: soft regions' mean error must stay under 1.5 x its value in docs/TRAINING.md's held-out table
#: (SOFT_TABLE_MEAN_MM) and under CLIP_GAIN of predicting no dynamics.
SOFT_TABLE_MEAN_MM = 2.09
CLIP_SOFT_MEAN_MM = 1.5 * SOFT_TABLE_MEAN_MM
CLIP_GAIN = 0.7
RUNTIME_VS_TORCH_M = 1e-5


@pytest.fixture(scope="module")
def clip():
    with np.load(CLIP) as z:
        return {k: z[k] for k in z.files}


def test_trained_demo_model_follows_the_simulation_on_a_held_out_clip(clip):
    sim = simulate.SoftTissueSimulator(betas=clip["betas"])
    r = sim.simulate(clip["poses"], clip["transl"], fps=60.0)
    motion = dict(poses=clip["poses"], transl=clip["transl"], betas=clip["betas"], offsets=r.offsets)
    regions = simulate.body_regions(sim.rig)
    soft = np.zeros(sim.rig.num_vertices, bool)
    for name in simulate.SOFT_REGIONS:
        soft |= regions[name]
    table = train.evaluate(str(TRAINED), [motion], {"soft": soft})
    row = table["soft"]
    assert row["dsnet_mean"] < CLIP_SOFT_MEAN_MM, row
    assert row["dsnet_mean"] < CLIP_GAIN * row["none_mean"], row
    assert row["dsnet_p99"] < row["none_p99"], row


def test_python_hierarchy_builder_gives_the_rust_builders_operators():
    body = dsnet.Model()
    stored = train.hierarchy_from_dynamics_file(str(TRAINED))
    built = hierarchy.build(body.character().shaped_template, body.faces, train.default_sizes(body.num_vertices))
    assert built.sizes == stored.sizes == [6890, 1723, 431, 108, 27]
    for a, b in zip(built.edges, stored.edges):
        np.testing.assert_array_equal(a, b)
    for a, b in zip(built.upsample, stored.upsample):
        for x, y in zip(a, b):
            np.testing.assert_array_equal(x, y)


def test_hierarchy_builder_refuses_bad_meshes():
    v = np.random.default_rng(0).normal(size=(8, 3))
    f = np.array([[0, 1, 2], [1, 2, 3], [4, 5, 6], [5, 6, 7]])  # two separate pieces
    with pytest.raises(ValueError, match="2 connected components"):
        hierarchy.build(v, f, [8, 4])
    with pytest.raises(ValueError, match="sizes"):
        hierarchy.build(v, f, [7, 4])
    with pytest.raises(ValueError, match="outside"):
        hierarchy.build(v[:6], f, [6, 3])


def test_posed_meshes_give_back_their_rest_pose_offsets(tmp_path):
    body = dsnet.Model()
    ch = dsnet.Model(dynamics="demo").character([0.3])
    rng = np.random.default_rng(1)
    poses = rng.normal(0, 0.3, (4, 72))
    transl = rng.normal(0, 0.5, (4, 3))
    offsets = rng.normal(0, 0.01, (4, body.num_vertices, 3)).astype(np.float32)
    verts = np.stack([ch.pose_with_offsets(poses[i], transl[i], offsets[i]) for i in range(4)])
    back = train.rest_pose_offsets(body, poses, transl, verts, [0.3])
    np.testing.assert_allclose(back, offsets, atol=2e-6)
    # The same through a folder with a PC2 file beside the motion.
    path = tmp_path / "m.pc2"
    with open(path, "wb") as f:
        f.write(b"POINTCACHE2\0" + struct.pack("<iiffi", 1, body.num_vertices, 0.0, 1.0, 4) + verts.astype("<f4").tobytes())
    np.savez(tmp_path / "m.npz", poses=poses, transl=transl, betas=[0.3])
    (m,) = train.load_folder(str(tmp_path), body=body, log=lambda *_: None)
    np.testing.assert_allclose(m["offsets"], offsets, atol=2e-6)
    assert m["features"].shape == (2, 204)


def test_pc2_reader_refuses_other_files(tmp_path):
    bad = tmp_path / "bad.pc2"
    bad.write_bytes(b"NOTAPC2" + bytes(40))
    with pytest.raises(ValueError, match="not a PC2 file"):
        train.read_pc2(str(bad))
    short = tmp_path / "short.pc2"
    short.write_bytes(b"POINTCACHE2\0" + struct.pack("<iiffi", 1, 10, 0.0, 1.0, 5) + bytes(12))
    with pytest.raises(ValueError, match="promises"):
        train.read_pc2(str(short))


def test_tiny_training_run_exports_what_libdsnet_reproduces(tmp_path):
    pytest.importorskip("torch")
    from dsnet import simple_motions

    sim = simulate.SoftTissueSimulator()
    motions = [simple_motions.jump(height=0.1, settle=0.1, lead_in=0.0), simple_motions.arm_swings(seconds=0.5, settle=0.1)]
    data = []
    for (poses, transl), r in zip(motions, sim.simulate_many(motions)):
        from dsnet.sim_dataset import research_features

        data.append(dict(poses=poses, transl=transl, offsets=r.offsets, features=research_features(poses, transl)))
    h = train.hierarchy_from_dynamics_file(str(TRAINED))
    cfg = train.TrainConfig(decoder_epochs=1, decoder_frame_stride=8, lstm_epochs=3)
    model, norms, report = train.train(data, h, cfg, log=lambda *_: None)
    dm = train.export(model, h, norms, dsnet.Model().character().shaped_template)
    blob = dm.to_bytes()
    torch_offsets = train.predict_torch(model, norms, data[0]["features"])
    lib = train.predict_libdsnet(blob, data[0]["poses"], data[0]["transl"])
    assert np.abs(lib[:2]).max() == 0.0  # the research start-up: no offsets in frames 0 and 1
    assert np.abs(lib[2:] - torch_offsets).max() < RUNTIME_VS_TORCH_M
    assert np.abs(torch_offsets).max() > 1e-4  # not trivially zero
