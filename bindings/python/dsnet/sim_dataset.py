"""Simulated training data for DSNet on the demo body (docs/TRAINING.md): motions from
:mod:`dsnet.simple_motions` at several speeds and body shapes, their soft-tissue simulation
(:mod:`dsnet.simulate`) and the research features libdsnet computes for them.

One ``.npz`` per motion with ``poses`` [F, 72], ``transl`` [F, 3], ``betas`` [B], ``offsets``
[F, V, 3] (rest-pose dynamic offsets, float32) and ``features`` [F - 2, 204] (libdsnet's research
features of frames 2.., the frames the research start-up runs the network on), plus ``kind``.

Command line (CPU: one core, about 50 ms per frame in batches of 8 motions)::

    python -m dsnet.sim_dataset OUT_DIR --motions 40 --seed 1
"""

from __future__ import annotations

import argparse
import os
import time
from typing import Iterable, List, Optional, Sequence, Tuple

import numpy as np


def research_features(poses: np.ndarray, transl: np.ndarray, model=None) -> np.ndarray:
    """libdsnet's research features [F - 2, 204] of frames 2.. of a motion (the frames a
    ``research`` start-up runs the network on), as the runtime computes them before input
    normalization (``Character.features()`` of a model with research feature input; the demo
    dynamics by default: features do not depend on the weights)."""
    import dsnet

    model = model if model is not None else dsnet.Model(dynamics="demo", teleport_distance=0.0)
    ch = model.character()
    out = []
    for i in range(len(poses)):
        ch.step(poses[i], transl[i])
        if i >= 2:
            out.append(ch.features())
    ch.close()
    return np.asarray(out, dtype=np.float32).reshape(-1, model.feature_width)


def shapes(count: int, rng: np.random.Generator, num_betas: int = 10) -> List[np.ndarray]:
    """``count`` body shapes: the mean shape first, then betas 0 and 1 drawn from N(0, 0.7²)
    (the demo body's first two shape directions: size and build), the others zero."""
    out = [np.zeros(num_betas)]
    for _ in range(count - 1):
        b = np.zeros(num_betas)
        b[:2] = rng.normal(0.0, 0.7, 2)
        out.append(b)
    return out


def generate(out_dir: str, motions: int = 40, shapes_count: int = 4, seed: int = 1, fps: float = 60.0, batch: int = 8, log=print) -> List[str]:
    """Simulates ``motions`` random motions (:func:`dsnet.simple_motions.random_motion`), spread
    over ``shapes_count`` body shapes, and writes one npz per motion into ``out_dir``. Returns
    the paths written."""
    import dsnet
    from . import simple_motions, simulate

    os.makedirs(out_dir, exist_ok=True)
    rng = np.random.default_rng(seed)
    feature_model = dsnet.Model(dynamics="demo", teleport_distance=0.0)
    body_shapes = shapes(shapes_count, rng)
    plan: List[Tuple[int, str, Tuple[np.ndarray, np.ndarray]]] = []
    for i in range(motions):
        kind, motion = simple_motions.random_motion(rng, fps)
        plan.append((i % shapes_count, kind, motion))
    paths = []
    start = time.perf_counter()
    frames = 0
    for s, betas in enumerate(body_shapes):
        sim = simulate.SoftTissueSimulator(betas=betas)
        mine = [(i, kind, m) for i, (shape, kind, m) in enumerate(plan) if shape == s]
        for b in range(0, len(mine), batch):
            chunk = mine[b : b + batch]
            results = sim.simulate_many([m for _, _, m in chunk], fps)
            for (i, kind, (poses, transl)), r in zip(chunk, results):
                path = os.path.join(out_dir, f"motion_{seed}_{i:03d}.npz")
                feats = research_features(poses, transl, feature_model)
                np.savez(path, poses=poses.astype(np.float32), transl=transl.astype(np.float32), betas=betas.astype(np.float32), offsets=r.offsets, features=feats, kind=kind, fps=fps)
                paths.append(path)
                frames += len(poses)
            log(f"shape {s}: {b + len(chunk)}/{len(mine)} motions, {frames} frames so far, {time.perf_counter() - start:.0f} s")
    return paths


def load(paths: Iterable[str]):
    """The motions of npz files as dicts (arrays loaded)."""
    out = []
    for p in paths:
        with np.load(p) as z:
            out.append(dict({k: z[k] for k in z.files}, path=p))
    return out


def main(argv: Optional[Sequence[str]] = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m dsnet.sim_dataset", description=__doc__.split("\n\n")[0])
    parser.add_argument("out_dir")
    parser.add_argument("--motions", type=int, default=40)
    parser.add_argument("--shapes", type=int, default=4)
    parser.add_argument("--seed", type=int, default=1)
    args = parser.parse_args(argv)
    paths = generate(args.out_dir, args.motions, args.shapes, args.seed)
    print(f"wrote {len(paths)} motions to {args.out_dir}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
