# A tiny data set as a studio would export it (docs/TRAINING.md section 3): posed meshes as PC2 point
# caches beside npz motions holding only poses and transl. Run from the repository root:
#   PYTHONPATH=bindings/python python docs/training/make_user_data.py
# A tiny "user" data set: posed mesh sequences as PC2 files beside npz motions (what a studio's
# simulation exports), made with dsnet.simulate.
import os, struct, numpy as np
from dsnet import simulate, simple_motions as sm
out = "target/sim/user_data"; os.makedirs(out, exist_ok=True)
sim = simulate.SoftTissueSimulator()
motions = [sm.jump(height=0.15, settle=0.3), sm.hops(count=2, settle=0.2), sm.locomotion(seconds=1.5, speed=2.5, run=True, settle=0.2), sm.arm_swings(seconds=1.2, settle=0.2)]
for i, ((p, t), r) in enumerate(zip(motions, sim.simulate_many(motions))):
    v = r.vertices.astype("<f4")
    with open(f"{out}/take{i}.pc2", "wb") as f:
        f.write(b"POINTCACHE2\0" + struct.pack("<iiffi", 1, v.shape[1], 0.0, 1.0, v.shape[0]) + v.tobytes())
    np.savez(f"{out}/take{i}.npz", poses=p, transl=t)
    print(i, len(p))
