# The held-out evaluation of docs/TRAINING.md: libdsnet against PyTorch on every held-out motion, then
# the quality table with the soft and stiff aggregates. Run from the repository root:
#   PYTHONPATH=bindings/python python docs/training/evaluate.py MODEL.dsnet.safetensors OUT.json
# (held-out motions from target/sim/heldout, written by python -m dsnet.sim_dataset).
import json, sys, time, glob
import numpy as np, torch
import dsnet
from dsnet import train, simulate, sim_dataset
torch.set_num_threads(1)
path = sys.argv[1]
held = sim_dataset.load(sorted(glob.glob("target/sim/heldout/*.npz")))
model, norms = train.torch_model_from_file(path)
worst = 0.0
for m in held:
    pt = train.predict_torch(model, norms, m["features"])
    lib = train.predict_libdsnet(path, m["poses"], m["transl"], m["betas"])
    worst = max(worst, float(np.abs(lib[2:] - pt).max()))
    assert np.abs(lib[:2]).max() == 0
t = time.perf_counter()
regions = simulate.body_regions(simulate.BodyRig())
soft = np.zeros(6890, bool); stiff = np.zeros(6890, bool)
for n in simulate.SOFT_REGIONS: soft |= regions[n]
for n in simulate.STIFF_REGIONS: stiff |= regions[n]
regions["soft (belly, chest, buttocks, thighs, upper arms)"] = soft
regions["stiff (head, hands, feet, shins)"] = stiff
table = train.evaluate(path, held, regions)
out = {"runtime_vs_torch_max_m": worst, "heldout_motions": len(held), "heldout_frames": int(sum(len(m["poses"]) for m in held)), "quality": table,
       "kinds": [str(m["kind"]) for m in held]}
json.dump(out, open(sys.argv[2], "w"), indent=1)
print(train.table_markdown(table)); print("runtime vs torch", worst)
