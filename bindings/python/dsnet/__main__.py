"""``python -m dsnet`` (also the ``dsnet`` console script): ``bake``, ``preview``, ``motion``,
``train`` (``dsnet.train``, docs/TRAINING.md).

    dsnet motion walk --seconds 10 --fps 120 -o walk.npz       # a procedural motion (AMASS-style)
    dsnet bake walk.npz -o walk.pc2                            # demo body + demo dynamics
    dsnet preview walk.npz -o preview.png                      # or from a baked .npz / .pc2
"""

from __future__ import annotations

import argparse
import os
import sys
import warnings
from pathlib import Path


def _model(args):
    import dsnet

    dyn = None if args.dynamics in (None, "none") else args.dynamics
    threads = args.threads if args.threads is not None else (os.cpu_count() or 1)
    return dsnet.Model(body=args.body, dynamics=dyn, threads=threads)


def _add_model_args(p):
    p.add_argument("--body", help="a *.body.safetensors file (default: the embedded demo body)")
    p.add_argument("--dynamics", default="demo",
                   help="a *.dsnet.safetensors file, 'demo' (default, with the demo body) or 'none'")
    p.add_argument("--betas", type=float, nargs="+", help="shape coefficients (default: the motion file's)")
    p.add_argument("--fps", type=float, help="frame rate to bake at (default: the model's, else the motion's)")
    p.add_argument("--frames", help="A:B, the frames of the resampled motion to bake (default: all)")
    p.add_argument("--up", choices=("y", "z"), default="y",
                   help="up axis of the output (default y: SMPL's frame; AMASS files are z-up and are rotated)")
    p.add_argument("--hands", choices=("index", "zero"), default="index",
                   help="SMPL's hand joints from a 52/55-joint motion: index-finger base (default) or zero")
    p.add_argument("--gain", type=float, default=1.0, help="multiply every dynamic offset by G (default 1)")
    p.add_argument("--threads", type=int, help="threads (default: all cores)")


def _prepare(args, model):
    from . import bake as _bake
    from . import motion as _motion

    m = _motion.load(getattr(args, "motion", None) or args.input)
    return _bake.prepare(model, m, betas=args.betas, fps=args.fps, frames=_bake.parse_frames(args.frames),
                         up=args.up, hands=args.hands)


def cmd_bake(args) -> int:
    from . import bake as _bake

    model = _model(args)
    prep = _prepare(args, model)
    res = _bake.bake(model, prep, args.output, fmt=args.format, gain=args.gain, offsets_only=args.offsets_only,
                     chunk=args.chunk, progress=sys.stderr.isatty())
    what = "dynamic offsets (rest pose)" if args.offsets_only else "posed vertices"
    status = "interrupted: " if res.interrupted else ""
    print(f"{status}wrote {res.frames} of {res.total} frames ({what}, {model.num_vertices} vertices, "
          f"{prep.fps:g} fps, {prep.up}-up, metres) to {res.path} in {res.seconds:.2f} s "
          f"({res.fps:,.0f} frames/s, {res.engine}); largest dynamic offset {1000 * res.max_offset:.1f} mm")
    if res.interrupted:
        print("the cache is valid and holds the frames baked before Ctrl-C")
    fmt = (args.format or Path(args.output).suffix.lstrip(".")).lower()
    if fmt in ("pc2", "mdd"):
        print(f"Blender: import the rest mesh (dsnet bake ... -o rest.obj --frames 0:1 or any OBJ of the body), add a "
              f"Mesh Cache modifier, format {fmt.upper()}, file {res.path}"
              + (", forward/up axes as exported (Y up)" if prep.up == "y" else ", Z up"))
    elif fmt == "obj":
        print("Blender: File > Import > Wavefront (.obj) (a sequence: one file per frame)")
    return 130 if res.interrupted else 0


def cmd_preview(args) -> int:
    from . import preview

    path = preview.preview(args.input, args.output, args=args)
    print(f"wrote {path}")
    return 0


def cmd_motion(args) -> int:
    from . import motion as _motion
    from . import procedural

    m = procedural.generate(args.kind, seconds=args.seconds, fps=args.fps, speed=args.speed, seed=args.seed,
                            layout=args.layout)
    out = Path(args.output)
    if out.suffix == ".smpl":
        _motion.save_smpl(out, m)
    else:
        _motion.save_amass(out, m)
    print(f"wrote {out}: {args.kind}, {m.num_frames} frames at {m.fps:g} fps, {m.layout}")
    return 0


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    if argv[:1] == ["train"]:  # its own parser (needs the dsnet[train] extra: torch)
        from . import train

        return train.main(argv[1:])
    ap = argparse.ArgumentParser(prog="dsnet", description="libdsnet tools: bake motions into deformation caches, "
                                 "preview them, make procedural motions")
    sub = ap.add_subparsers(dest="command", required=True)
    sub.add_parser("train", help="train a DSNet on motions with mesh sequences (dsnet[train]; see `dsnet train -h`)")
    b = sub.add_parser("bake", help="bake a motion (.npz AMASS, .smpl) into a cache (.pc2, .mdd, .npz, .obj)")
    b.add_argument("motion")
    b.add_argument("-o", "--output", required=True)
    b.add_argument("--format", choices=("pc2", "mdd", "npz", "obj"), help="default: from the extension")
    b.add_argument("--offsets-only", action="store_true", help="write the dynamic offsets instead of the posed mesh")
    b.add_argument("--chunk", type=int, default=256, help="frames per parallel chunk (default 256)")
    _add_model_args(b)
    b.set_defaults(func=cmd_bake)
    p = sub.add_parser("preview", help="a PNG of a motion or a baked .npz/.pc2/.mdd: frames front and side, "
                       "coloured by dynamic offset, and the offsets over time (needs matplotlib: dsnet[preview])")
    p.add_argument("input")
    p.add_argument("-o", "--output", default="preview.png")
    p.add_argument("--count", type=int, default=5, help="frames shown (4-6 fit; default 5)")
    _add_model_args(p)
    p.set_defaults(func=cmd_preview)
    m = sub.add_parser("motion", help="write a procedural motion (.npz AMASS-style z-up, or .smpl y-up)")
    m.add_argument("kind", choices=("walk", "run", "jump", "arms", "demo"))
    m.add_argument("-o", "--output", required=True)
    m.add_argument("--seconds", type=float, default=4.0)
    m.add_argument("--fps", type=float, default=120.0)
    m.add_argument("--speed", type=float, default=1.0)
    m.add_argument("--seed", type=int, default=0)
    m.add_argument("--layout", choices=("smpl", "smplh", "smplx"), default="smplh")
    m.set_defaults(func=cmd_motion)
    args = ap.parse_args(argv)
    from .motion import MotionError
    from .cache import CacheError
    import dsnet

    def show(message, category, filename, lineno, file=None, line=None):
        print(f"dsnet {args.command}: warning: {message}", file=sys.stderr)

    try:
        with warnings.catch_warnings():
            warnings.simplefilter("always")
            warnings.showwarning = show
            return args.func(args)
    except (MotionError, CacheError, dsnet.Error, OSError) as e:
        print(f"dsnet {args.command}: {e}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
