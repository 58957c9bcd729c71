"""A corpus of broken motion files, written by :func:`write_corpus` (no binary blobs in the tree):
each entry is a file name and a piece of the error message the reader must give (the key or
shape that is wrong): hand-written cases for every validation rule of dsnet.motion's readers,
the inputs the motion fuzzer (fuzz/motion/fuzz_motion.py) crashed on, and
:func:`write_mutations`: deterministic bit flips, truncations and zip header edits of valid
files, which must load into a valid motion (:func:`motion_problem`) or raise MotionError naming
the file. Used by test_motion.py; run as a script to write the corpus to a folder."""

from __future__ import annotations

import io
import struct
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


def _split(n=5, **over):
    """An AMASS SMPL-X file with split keys (root_orient, pose_body, pose_hand, pose_jaw, pose_eye)."""
    d = {"root_orient": np.zeros((n, 3)), "pose_body": np.zeros((n, 63)), "pose_hand": np.zeros((n, 90)),
         "pose_jaw": np.zeros((n, 3)), "pose_eye": np.zeros((n, 6)), "trans": np.zeros((n, 3)),
         "betas": np.zeros(16), "mocap_frame_rate": np.array(30.0)}
    d.update(over)
    return {k: v for k, v in d.items() if v is not None}


def _longdouble_overflow(count) -> bytes:
    """``count`` long doubles of 1e4000 (beyond float64; on platforms without an 80-bit long
    double, float64 infinities)."""
    if np.dtype(np.longdouble).itemsize == 16:
        a = np.full(count, np.longdouble("1e4000"), "<f16")
    else:
        a = np.full(count, np.inf, "<f8")
    return a.tobytes()


def _nan(shape, at):
    a = np.zeros(shape)
    a[at] = np.nan
    return a


def _npz(arrays, compressed=False) -> bytes:
    buf = io.BytesIO()
    (np.savez_compressed if compressed else np.savez)(buf, **arrays)  # object arrays are pickled on write
    return buf.getvalue()


def npy(descr, shape, data=b"", fortran=False, header=None, version=(1, 0)) -> bytes:
    """An ``.npy`` member written by hand: the header dict (or ``header`` verbatim), then ``data``."""
    h = header if header is not None else f"{{'descr': {descr!r}, 'fortran_order': {fortran!r}, 'shape': {shape!r}, }}"
    h += " " * ((64 - (12 + len(h) + 1) % 64) % 64) + "\n"
    size = struct.pack("<H", len(h)) if version[0] == 1 else struct.pack("<I", len(h))
    return b"\x93NUMPY" + bytes(version) + size + h.encode("latin1") + data


def zip_members(members, compression=zipfile.ZIP_STORED) -> bytes:
    """A zip of ``[(name, bytes)]`` with correct CRCs (duplicate names allowed)."""
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w", compression) as z:
        for name, body in members:
            with z.open(name, "w") as w:  # (writestr warns on a duplicate name)
                w.write(body)
    return buf.getvalue()


def _valid_members(arrays):
    """``arrays`` as ``[(name.npy, npy bytes)]`` (numpy's writer), to edit one member."""
    with zipfile.ZipFile(io.BytesIO(_npz(arrays))) as z:
        return [(i.filename, z.read(i)) for i in z.infolist()]


def _with_member(arrays, name, body):
    return zip_members([(n, body if n == name else b) for n, b in _valid_members(arrays)])


def _central(raw: bytes):
    """Offsets of the central directory headers of ``raw``, in order, and of its end record."""
    eocd = raw.rindex(b"PK\x05\x06")
    (count, size, start) = struct.unpack("<HII", raw[eocd + 10:eocd + 20])
    out, at = [], start
    for _ in range(count):
        out.append(at)
        n, x, c = struct.unpack("<HHH", raw[at + 28:at + 34])
        at += 46 + n + x + c
    return out, eocd


def patch(raw: bytes, where: str, offset: int, fmt: str, value, member=0) -> bytes:
    """``raw`` with the field at ``offset`` (struct ``fmt``) of member ``member``'s central (``"c"``)
    or local (``"l"``) header, or of the end record (``"e"``), set to ``value``."""
    cds, eocd = _central(raw)
    if where == "e":
        base = eocd
    elif where == "c":
        base = cds[member]
    else:
        base = struct.unpack("<I", raw[cds[member] + 42:cds[member] + 46])[0]
    out = bytearray(raw)
    struct.pack_into(fmt, out, base + offset, value)
    return bytes(out)


#: Central directory fields (offset in the header, struct format) and local header fields.
C_FLAGS, C_METHOD, C_CRC, C_CSIZE, C_USIZE, C_NAMELEN, C_OFFSET = 8, 10, 16, 20, 24, 28, 42
L_METHOD, L_NAMELEN = 8, 26
E_COUNT, E_CDSIZE, E_CDOFFSET = 10, 12, 16


def _poses_f8(shape, values=0.0):
    return np.full(shape, values, "<f8").tobytes()


def _entries():
    """(file name, arrays or raw bytes, expected message fragment)."""
    obj = np.empty(2, dtype=object)
    obj[0], obj[1] = {"a": 1}, [2]
    valid = _npz(_amass())
    # hand-written .npy members of the AMASS file in place of its 'poses' (10 x 156 f8)
    poses_as = lambda body: _with_member(_amass(), "poses.npy", body)  # noqa: E731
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
        ("nan_body.smpl", _smpl(bodyPose=_nan((10, 22, 3), (9, 21, 2))), "'bodyPose'"),
        # --- found by fuzz/motion/fuzz_motion.py (2026-12-22) ---
        # a member without the .npy magic: numpy's loader returns its raw bytes (AttributeError)
        ("fuzz_raw_member.npz", poses_as(b"\x00" * 64), "not a .npy array"),
        ("fuzz_raw_member_no_ext.npz", zip_members(_valid_members(_amass())[1:] + [("poses", b"raw bytes")]),
         "not a .npy array"),
        # an unbalanced header: numpy's header filter raises tokenize.TokenError
        ("fuzz_header_token_error.smpl",
         _with_member(_smpl(), "bodyPose.npy", npy(None, None, header="{'descr': '<f8', 'shape': (10, 22, 3")),
         "broken .npy header"),
        # a UCS-4 gender beyond U+10FFFF: numpy's .item() raised SystemError. The gender is read before
        # the motion's values are checked, so the huge angles report the error (test_motion.py checks
        # that the gender alone loads, as U+FFFD)
        ("fuzz_gender_bad_code_point.npz",
         _with_member(_amass(poses=np.full((10, 156), 1e6)), "gender.npy", npy("<U1", (), b"\xff" * 4)),
         "poses"),
        # --- resource bombs: refused before allocating ---
        ("bomb_npy_100gb.npz", poses_as(npy("<f8", (10 ** 8, 156))), "declares shape (100000000, 156)"),
        ("bomb_npy_1gb.npz", poses_as(npy("<f8", (1 << 27,))), "holds 0 bytes"),
        ("bomb_npy_string_itemsize.npz", _with_member(_amass(), "gender.npy", npy("<U200000000", ())), "'gender'"),
        ("bomb_npy_zero_itemsize.npz", poses_as(npy("|V0", (10 ** 12,))), "1000000000000 elements"),
        ("bomb_zip_declared_4gb.npz", patch(valid, "c", C_USIZE, "<I", 0xFFFFFFF0), "declares 4294967280 bytes"),
        ("bomb_zip_declared_total.npz",
         patch(patch(valid, "c", C_USIZE, "<I", 0x60000000), "c", C_USIZE, "<I", 0x60000000, member=1),
         "in all"),
        ("bomb_many_members.npz", zip_members([(f"k{i}.npy", b"") for i in range(300)]), "300 members"),
        # --- container: zip and .npy structure ---
        ("duplicate_key.npz",
         zip_members(_valid_members(_amass()) + [("poses", npy("<f8", (10, 156), _poses_f8(1560)))]),
         "appears twice"),
        ("npy_version_3.npz", poses_as(npy("<f8", (10, 156), _poses_f8(1560), version=(3, 0))), "version (3, 0)"),
        ("npy_version_2_short.npz", poses_as(npy("<f8", (10, 156), _poses_f8(1559), version=(2, 0))),
         "holds 12472 bytes"),
        ("npy_header_not_dict.npz", poses_as(npy(None, None, header="[1, 2, 3]")), "broken .npy header"),
        ("npy_header_missing_shape.npz", poses_as(npy(None, None, header="{'descr': '<f8', 'fortran_order': False}")),
         "broken .npy header"),
        ("npy_header_bad_descr.npz", poses_as(npy("<q9", (10, 156))), "broken .npy header"),
        ("npy_header_shape_text.npz", poses_as(npy("<f8", "ten")), "broken .npy header"),
        ("npy_header_too_long.npz", poses_as(npy(None, None, header="{'descr': '<f8', 'fortran_order': False, "
                                                 "'shape': (10, 156), 'x': '" + "y" * 20000 + "'}")), "'poses'"),
        ("npy_negative_shape.npz", poses_as(npy("<f8", (-10, 156))), "negative dimension"),
        ("npy_short_data.npz", poses_as(npy("<f8", (10, 156), _poses_f8(1559))), "holds 12472 bytes"),
        ("npy_cut_magic.npz", poses_as(b"\x93NUM"), "not a .npy array"),
        ("npy_structured.npz", poses_as(npy([("a", "<f8")], (10,), _poses_f8(10))), "dtype"),
        ("bad_crc.npz", patch(valid, "c", C_CRC, "<I", 0x12345678), "CRC"),
        ("unknown_compression.npz", patch(patch(valid, "c", C_METHOD, "<H", 99), "l", L_METHOD, "<H", 99),
         "compression"),
        ("encrypted.npz", patch(valid, "c", C_FLAGS, "<H", 1), "encrypted"),
        ("central_offset_past_end.npz", patch(valid, "c", C_OFFSET, "<I", len(valid) + 100), "'poses'"),
        ("local_name_mismatch.npz", patch(valid, "l", L_NAMELEN, "<H", 3), "'poses'"),
        ("eocd_cd_size_wrong.npz", patch(valid, "e", E_CDSIZE, "<I", 3), "not an .npz"),
        ("eocd_offset_wrong.npz", patch(valid, "e", E_CDOFFSET, "<I", 7), "'poses' cannot be read"),
        ("cut_in_central_directory.npz", valid[:-40], "not an .npz"),
        # --- AMASS keys ---
        ("poses_complex.npz", _amass(poses=np.zeros((10, 156), complex)), "'poses' has dtype complex128"),
        ("poses_bool.npz", _amass(poses=np.zeros((10, 156), bool)), "'poses' has dtype bool"),
        ("poses_float128_overflow.npz", poses_as(npy("<f16" if np.dtype(np.longdouble).itemsize == 16 else "<f8",
                                                     (10, 156), _longdouble_overflow(1560))), "'poses'"),
        ("poses_width_0.npz", _amass(poses=np.zeros((10, 0))), "'poses' has shape (10, 0)"),
        ("poses_3d.npz", _amass(poses=np.zeros((10, 52, 3))), "'poses' has shape (10, 52, 3)"),
        ("poses_scalar.npz", _amass(poses=np.array(1.0)), "'poses' has shape ()"),
        ("poses_inf.npz", _amass(poses=np.full((10, 156), -np.inf)), "'poses' holds a non-finite value"),
        ("trans_dtype.npz", _amass(trans=np.array([["x"] * 3] * 10)), "'trans' has dtype"),
        ("trans_width_4.npz", _amass(trans=np.zeros((10, 4))), "'trans' has shape (10, 4)"),
        ("huge_translation.npz", _amass(trans=np.full((10, 3), 1e7)), "trans"),
        ("betas_nan.npz", _amass(betas=_nan(16, 3)), "'betas' holds a non-finite value"),
        ("betas_huge.npz", _amass(betas=np.full(16, 1e5)), "betas"),
        ("betas_per_frame_empty.npz", _amass(betas=np.zeros((0, 16))), "'betas' has shape (0, 16)"),
        ("betas_text.npz", _amass(betas=np.array(["a"])), "'betas' has dtype"),
        ("framerate_too_high.npz", _amass(mocap_framerate=np.array(1e5)), "'mocap_framerate' is 100000.0"),
        ("framerate_too_low.npz", _amass(mocap_framerate=np.array(0.5)), "'mocap_framerate' is 0.5"),
        ("framerate_inf.npz", _amass(mocap_framerate=np.array(np.inf)), "'mocap_framerate' is inf"),
        ("framerate_two_values.npz", _amass(mocap_framerate=np.array([30.0, 60.0])),
         "'mocap_framerate' must be one number"),
        ("framerate_bool.npz", _amass(mocap_framerate=np.array(True)), "'mocap_framerate' must be one number"),
        ("framerate_complex.npz", _amass(mocap_framerate=np.array(30j)), "'mocap_framerate' must be one number"),
        ("smplx_frame_rate_zero.npz", _amass(width=165, mocap_framerate=None, mocap_frame_rate=np.array(0.0)),
         "'mocap_frame_rate'"),
        ("num_betas_negative.npz", _amass(num_betas=np.array(-1)), "'num_betas' is -1"),
        ("num_betas_fraction.npz", _amass(num_betas=np.array(2.5)), "'num_betas' is 2.5"),
        ("num_betas_nan.npz", _amass(num_betas=np.array(np.nan)), "'num_betas' is nan"),
        ("num_betas_text.npz", _amass(num_betas=np.array("10")), "'num_betas' must be one number"),
        ("gender_float.npz", _amass(gender=np.array(1.5)), "'gender' must be a string"),
        ("gender_two.npz", _amass(gender=np.array(["male", "female"])), "'gender' must be a string"),
        ("smplx_split_missing_root.npz", {"pose_body": np.zeros((5, 63)), "trans": np.zeros((5, 3)),
                                          "mocap_frame_rate": np.array(30.0)}, "missing key 'root_orient'"),
        ("smplx_split_missing_body.npz", {"root_orient": np.zeros((5, 3)), "trans": np.zeros((5, 3)),
                                          "mocap_frame_rate": np.array(30.0)}, "missing key 'pose_body'"),
        ("smplx_split_root_width.npz", _split(root_orient=np.zeros((5, 4))), "'root_orient' has shape (5, 4)"),
        ("smplx_split_hand_width.npz", _split(pose_hand=np.zeros((5, 45))), "'pose_hand' has shape (5, 45)"),
        ("smplx_split_jaw_frames.npz", _split(pose_jaw=np.zeros((6, 3))), "'pose_jaw' has 6 frames"),
        ("smplx_split_eye_1d.npz", _split(pose_eye=np.zeros(6)), "'pose_eye' has shape (6,)"),
        ("smplx_split_nan_hand.npz", _split(pose_hand=_nan((5, 90), (4, 89))), "'pose_hand' holds a non-finite"),
        ("smplx_split_no_frames.npz", _split(n=0), "no frames"),
        ("smplx_split_trans.npz", _split(trans=np.zeros((4, 3))), "'trans' has shape (4, 3)"),
        ("smplx_split_text_body.npz", _split(pose_body=np.array([["a"] * 63] * 5)), "'pose_body' has dtype"),
        # --- .smpl keys ---
        ("smpl_version_missing.smpl", _smpl(smplVersion=None), "missing key 'poses'"),  # load() reads it as AMASS
        ("smpl_version_fraction.smpl", _smpl(smplVersion=np.array(1.5)), "'smplVersion' is 1.5"),
        ("smpl_version_text.smpl", _smpl(smplVersion=np.array("1")), "'smplVersion' must be one number"),
        ("smpl_version_negative.smpl", _smpl(smplVersion=np.array(-1)), "'smplVersion' is -1"),
        ("codec_text.smpl", _smpl(codecVersion=np.array("1")), "'codecVersion' must be one number"),
        ("codec_nan.smpl", _smpl(codecVersion=np.array(np.nan)), "'codecVersion' is nan"),
        ("body_pose_missing.smpl", _smpl(bodyPose=None), "missing key 'bodyPose'"),
        ("body_pose_no_frames.smpl", _smpl(n=0), "'bodyPose' has no frames"),
        ("body_pose_flat.smpl", _smpl(bodyPose=np.zeros((10, 66))), "'bodyPose' has shape (10, 66)"),
        ("body_pose_complex.smpl", _smpl(bodyPose=np.zeros((10, 22, 3), complex)), "'bodyPose' has dtype"),
        ("body_pose_inf.smpl", _smpl(bodyPose=np.full((10, 22, 3), np.inf)), "'bodyPose' holds a non-finite"),
        ("body_pose_huge.smpl", _smpl(bodyPose=np.full((10, 22, 3), 1e5)), "poses"),
        ("frame_count_text.smpl", _smpl(frameCount=np.array("10")), "'frameCount' must be one number"),
        ("frame_count_nan.smpl", _smpl(frameCount=np.array(np.nan)), "'frameCount' is nan"),
        ("frame_rate_zero.smpl", _smpl(frameRate=np.array(0.0)), "'frameRate' is 0.0"),
        ("frame_rate_huge.smpl", _smpl(frameRate=np.array(1e300)), "'frameRate' is 1e+300"),
        ("frame_rate_tiny.smpl", _smpl(frameRate=np.array(1e-300)), "'frameRate' is 1e-300"),
        ("translation_frames.smpl", _smpl(bodyTranslation=np.zeros((11, 3))), "'bodyTranslation' has shape (11, 3)"),
        ("translation_nan.smpl", _smpl(bodyTranslation=_nan((10, 3), (0, 0))), "'bodyTranslation' holds a non-finite"),
        ("right_hand_frames.smpl", _smpl(rightHandPose=np.zeros((9, 15, 3))), "'rightHandPose' has shape (9, 15, 3)"),
        ("head_pose_shape.smpl", _smpl(smplVersion=np.array(2), headPose=np.zeros((10, 2, 3))),
         "'headPose' has shape (10, 2, 3)"),
        ("shape_parameters_2d.smpl", _smpl(shapeParameters=np.zeros((2, 10))), "'shapeParameters' has shape (2, 10)"),
        ("shape_parameters_nan.smpl", _smpl(shapeParameters=_nan(10, 9)), "'shapeParameters' holds a non-finite"),
        ("gender_pickled.smpl", _smpl(gender=obj), "pickled"),
        ("smpl_compressed_bad_crc.smpl", patch(_npz(_smpl(), compressed=True), "c", C_CRC, "<I", 0, member=7),
         "'bodyPose'"),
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


def motion_problem(m) -> "str | None":
    """What is wrong with a motion a reader returned (None: a valid motion): float32 poses
    ``[F >= 1, J, 3]`` with J the layout's joint count, translations ``[F, 3]``, 1-D betas, all
    finite and within the runtime's limits, a frame rate within the readers' range."""
    import dsnet.motion as M

    if not isinstance(m, M.Motion):
        return f"returned {type(m).__name__}"
    p, t, b = m.poses, m.trans, m.betas
    if m.layout not in M.LAYOUTS or p.dtype != np.float32 or t.dtype != np.float32 or b.dtype != np.float32:
        return f"layout {m.layout!r}, dtypes {p.dtype} {t.dtype} {b.dtype}"
    if not (p.ndim == 3 and p.shape[0] >= 1 and p.shape[1:] == (M.LAYOUTS[m.layout], 3)):
        return f"poses shape {p.shape} for layout {m.layout}"
    if t.shape != (p.shape[0], 3) or b.ndim != 1:
        return f"trans shape {t.shape}, betas shape {b.shape} for poses {p.shape}"
    for name, a, limit in (("poses", p, M.MAX_POSE_ANGLE), ("trans", t, M.MAX_TRANSLATION), ("betas", b, 1e3)):
        if not np.isfinite(a).all() or (a.size and np.abs(a).max() > limit):
            return f"{name} not finite or beyond {limit:g}"
    if not (isinstance(m.fps, float) and M.MIN_FRAME_RATE <= m.fps <= M.MAX_FRAME_RATE):
        return f"frame rate {m.fps!r}"
    if m.up not in ("y", "z") or not isinstance(m.gender, str):
        return f"up {m.up!r}, gender {m.gender!r}"
    return None


def _valid_files():
    """(name, bytes) of valid files: the writers' (deflated) output and numpy's stored npz."""
    import tempfile

    import dsnet.motion as M

    rng = np.random.default_rng(3)
    out = []
    with tempfile.TemporaryDirectory() as tmp:
        for layout, save, ext, up in (("smplh", M.save_smpl, "smpl", "y"), ("smplx", M.save_amass, "npz", "z"),
                                      ("smpl", M.save_amass, "npz", "y"), ("smplx", M.save_smpl, "smpl", "z")):
            m = M.Motion(poses=rng.normal(0, 0.3, (4, M.LAYOUTS[layout], 3)), trans=rng.normal(0, 1, (4, 3)),
                         fps=30.0, betas=rng.normal(0, 1, 10), gender="male", layout=layout, up=up)
            path = Path(tmp) / f"w.{ext}"
            save(path, m)
            out.append((f"{save.__name__}_{layout}.{ext}", path.read_bytes()))
    out += [("stored_amass.npz", _npz(_amass(n=4))), ("stored_smpl.smpl", _npz(_smpl(n=4))),
            ("stored_split.npz", _npz(_split(n=4)))]
    return out


def _mutations(raw: bytes):
    """(kind, bytes): 30 single-bit flips spread over the file, 9 truncations and zip header edits
    of the first and last member's central and local headers and of the end record."""
    n = len(raw)
    for k in range(30):
        pos = k * n // 30 + k % 7
        out = bytearray(raw)
        out[pos % n] ^= 1 << (k % 8)
        yield f"flip{k}", bytes(out)
    for j in range(1, 9):
        yield f"cut{j}", raw[: n * j // 9]
    yield "cut_last", raw[:-1]
    count = len(_central(raw)[0])
    for member in sorted({0, count - 1}):
        cd = _central(raw)[0][member]
        csize, usize = struct.unpack("<II", raw[cd + 20:cd + 28])
        method = struct.unpack("<H", raw[cd + 10:cd + 12])[0]
        for label, where, off, fmt, value in (
            ("usize+1", "c", C_USIZE, "<I", usize + 1), ("usize-1", "c", C_USIZE, "<I", max(usize - 1, 0)),
            ("usize0", "c", C_USIZE, "<I", 0), ("csize+1", "c", C_CSIZE, "<I", csize + 1),
            ("csize-1", "c", C_CSIZE, "<I", max(csize - 1, 0)), ("method", "c", C_METHOD, "<H", 8 - method),
            ("lmethod", "l", L_METHOD, "<H", 8 - method), ("namelen+1", "c", C_NAMELEN, "<H", 10),
            ("offset+1", "c", C_OFFSET, "<I", 1), ("lnamelen", "l", L_NAMELEN, "<H", 1),
        ):
            yield f"m{member}_{label}", patch(raw, where, off, fmt, value, member)
    yield "eocd_count-1", patch(raw, "e", E_COUNT, "<H", count - 1)
    yield "eocd_offset-1", patch(raw, "e", E_CDOFFSET, "<I", _central(raw)[0][0] - 1)


def write_mutations(folder) -> list:
    """Writes the mutations of every valid file into ``folder``; returns their paths."""
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    out = []
    for name, raw in _valid_files():
        stem, ext = name.rsplit(".", 1)
        for kind, body in _mutations(raw):
            path = folder / f"mut_{stem}_{kind}.{ext}"
            path.write_bytes(body)
            out.append(path)
    return out


if __name__ == "__main__":
    for p, e in write_corpus(sys.argv[1] if len(sys.argv) > 1 else "motion_corpus"):
        print(p, "->", e)
    for p in write_mutations(sys.argv[1] if len(sys.argv) > 1 else "motion_corpus"):
        print(p, "-> a valid motion or MotionError")
