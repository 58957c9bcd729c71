"""A corpus of broken motion files, written by :func:`write_corpus` (no binary blobs in the tree):
each entry is a file name and a piece of the error message the reader must give (the key or
shape that is wrong). Used by test_motion.py; run as a script to write the corpus to a folder."""

from __future__ import annotations

import io
import pickle
import sys
import zipfile
from pathlib import Path

import numpy as np


def _amass(n=10, width=156, **over):
    d = {"poses": np.zeros((n, width)), "trans": np.zeros((n, 3)), "betas": np.zeros(16),
         "mocap_framerate": np.array(120.0), "gender": np.array("female")}
    d.update(over)
    return {k: v for k, v in d.items() if v is not None}


def _smpl(n=10, **over):
    d = {"codecVersion": np.array(1), "smplVersion": np.array(1), "gender": np.array(0),
         "shapeParameters": np.zeros(10), "frameCount": np.array(n), "frameRate": np.array(30.0),
         "bodyTranslation": np.zeros((n, 3)), "bodyPose": np.zeros((n, 22, 3)),
         "leftHandPose": np.zeros((n, 15, 3)), "rightHandPose": np.zeros((n, 15, 3))}
    d.update(over)
    return {k: v for k, v in d.items() if v is not None}


def _nan(shape, at):
    a = np.zeros(shape)
    a[at] = np.nan
    return a


def _entries():
    """(file name, arrays or raw bytes, expected message fragment)."""
    obj = np.empty(2, dtype=object)
    obj[0], obj[1] = {"a": 1}, [2]
    return [
        ("missing_trans.npz", _amass(trans=None), "'trans'"),
        ("nan_poses.npz", _amass(poses=_nan((10, 156), (3, 7))), "poses"),
        ("inf_trans.npz", _amass(trans=np.full((10, 3), np.inf)), "trans"),
        ("framerate_zero.npz", _amass(mocap_framerate=np.array(0.0)), "mocap_framerate"),
        ("framerate_negative.npz", _amass(mocap_framerate=np.array(-60.0)), "mocap_framerate"),
        ("framerate_nan.npz", _amass(mocap_framerate=np.array(np.nan)), "mocap_framerate"),
        ("framerate_text.npz", _amass(mocap_framerate=np.array("120")), "mocap_framerate"),
        ("framerate_missing.npz", _amass(mocap_framerate=None), "mocap_framerate"),
        ("poses_width_150.npz", _amass(width=150), "(10, 150)"),
        ("poses_1d.npz", _amass(poses=np.zeros(156)), "'poses'"),
        ("poses_text.npz", _amass(poses=np.array([["a"] * 156] * 10)), "'poses'"),
        ("poses_pickled.npz", _amass(poses=obj), "pickled"),
        ("gender_pickled.npz", _amass(gender=obj), "pickled"),
        ("poses_missing.npz", _amass(poses=None), "'poses'"),
        ("no_frames.npz", _amass(n=0), "no frames"),
        ("trans_frames.npz", _amass(trans=np.zeros((9, 3))), "'trans'"),
        ("huge_angle.npz", _amass(poses=np.full((10, 156), 1e6)), "poses"),
        ("betas_3d.npz", _amass(betas=np.zeros((2, 2, 2))), "'betas'"),
        ("num_betas_too_many.npz", _amass(width=165, num_betas=np.array(40), mocap_framerate=None,
                                          mocap_frame_rate=np.array(30.0)), "'num_betas'"),
        ("smplx_split_shapes.npz", {"root_orient": np.zeros((5, 3)), "pose_body": np.zeros((5, 60)),
                                    "trans": np.zeros((5, 3)), "mocap_frame_rate": np.array(30.0)}, "'pose_body'"),
        ("smplx_split_frames.npz", {"root_orient": np.zeros((5, 3)), "pose_body": np.zeros((4, 63)),
                                    "trans": np.zeros((5, 3)), "mocap_frame_rate": np.array(30.0)}, "'pose_body'"),
        ("not_a_zip.npz", b"this is not a zip file at all\n" * 4, "not an .npz"),
        ("empty.npz", b"", "not an .npz"),
        ("truncated.npz", "TRUNCATE", "npz"),
        ("bad_version.smpl", _smpl(smplVersion=np.array(7)), "'smplVersion'"),
        ("codec_2.smpl", _smpl(codecVersion=np.array(2)), "'codecVersion'"),
        ("body_pose_shape.smpl", _smpl(bodyPose=np.zeros((10, 21, 3))), "'bodyPose'"),
        ("frame_count.smpl", _smpl(frameCount=np.array(11)), "'frameCount'"),
        ("hand_shape.smpl", _smpl(leftHandPose=np.zeros((10, 14, 3))), "'leftHandPose'"),
        ("frame_rate_missing.smpl", _smpl(frameRate=None), "'frameRate'"),
        ("translation_shape.smpl", _smpl(bodyTranslation=np.zeros((10, 2))), "'bodyTranslation'"),
        ("nan_body.smpl", _smpl(bodyPose=_nan((10, 22, 3), (9, 21, 2))), "poses"),
    ]


def write_corpus(folder) -> list:
    """Writes every broken file into ``folder``; returns ``[(path, expected fragment)]``."""
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    out = []
    for name, content, expected in _entries():
        path = folder / name
        if isinstance(content, bytes):
            path.write_bytes(content)
        elif content == "TRUNCATE":
            buf = io.BytesIO()
            np.savez(buf, **_amass())
            path.write_bytes(buf.getvalue()[: len(buf.getvalue()) // 2])
        else:
            buf = io.BytesIO()
            np.savez(buf, **content)  # allow_pickle is True on write: object arrays are pickled
            path.write_bytes(buf.getvalue())
        out.append((path, expected))
    return out


if __name__ == "__main__":
    for p, e in write_corpus(sys.argv[1] if len(sys.argv) > 1 else "motion_corpus"):
        print(p, "->", e)
