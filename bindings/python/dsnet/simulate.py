"""A soft-tissue simulation of a skinned body: the ground truth that DSNet is trained on when real
registrations are not at hand (docs/TRAINING.md).

The body (the embedded demo body by default, or any body file) is posed by libdsnet without
dynamics; every vertex's flesh is a damped spring pulled towards its skinned position, with
springs between mesh neighbours so the surface moves coherently. With ``u`` the flesh's
displacement from the skinned position (world frame) and ``s`` the skinned position::

    u'' = -s'' - (K + k_n L) u - (C + c_n L) u'

``K``, ``C`` are per-vertex stiffness and damping from the softness map (:func:`softness_map`):
``K = (2 pi f)^2`` with ``f = f_stiff^(1 - s) f_soft^s`` and ``C = 2 zeta 2 pi f`` with ``zeta``
interpolated from ``zeta_stiff`` to ``zeta_soft``; ``L = (D - A) / mean degree`` is the mesh
graph's Laplacian, ``k_n = neighbour_stiffness (2 pi f_soft)^2`` and
``c_n = 2 neighbour_damping sqrt(k_n)``. Gravity is not simulated: the sag belongs to the rest
shape, so a body standing still has no dynamic offset.

The skinned positions are piecewise linear in time between frames, so ``s''`` is a velocity
jump at each frame (applied to ``u'`` as an impulse) and zero in between; inside a frame the
equation is integrated with ``substeps`` steps of the trapezoidal rule (implicit, second order,
unconditionally stable, no numerical damping): each step solves ``(I + h/2 B + h^2/4 A) v1 =
v0 - h A u0 - h/2 B v0 - h^2/4 A v0`` by Jacobi-preconditioned conjugate gradients (the matrix
is symmetric positive definite and close to the identity; scipy's sparse products are used when
scipy is installed, numpy alone otherwise; relative residual 1e-10). The offset of frame ``n`` depends on frames up to ``n`` only.

The dynamic offset DSNet learns is ``u`` mapped back to the rest pose by the inverse of each
vertex's blended skinning transform (``sum_k w_k R_jk``, the 3x3 part): posing the rest-pose
offset with libdsnet gives back exactly the simulated surface.

API::

    sim = SoftTissueSimulator()                        # the demo body, default parameters
    result = sim.simulate(poses, transl, fps=60)       # poses [F, 72], transl [F, 3]
    result.offsets          # [F, V, 3] rest-pose dynamic offsets (what DSNet predicts)
    result.world_offsets    # [F, V, 3] simulated minus skinned positions
    result.skinned          # [F, V, 3] the skinned (no dynamics) vertices
    result.vertices         # skinned + world_offsets
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Dict, Optional

import numpy as np

#: Body regions of :func:`body_regions` and their base softness (0 stiff .. 1 soft).
REGION_SOFTNESS: Dict[str, float] = {
    "belly": 1.0,
    "buttocks": 0.9,
    "chest": 0.8,
    "thighs": 0.8,
    "upper_arms": 0.8,
    "hips": 0.5,
    "shoulders": 0.3,
    "forearms": 0.1,
    "back": 0.1,
    "neck": 0.05,
    "shins": 0.05,
    "head": 0.0,
    "hands": 0.0,
    "feet": 0.0,
}
#: Regions of bone under thin skin: they keep their base softness (not smoothed into).
RIGID_REGIONS = ("head", "hands", "feet")
#: The regions DSNet is for and the ones that must not wobble (the checks compare them).
SOFT_REGIONS = ("belly", "chest", "buttocks", "thighs", "upper_arms")
STIFF_REGIONS = ("head", "hands", "feet", "shins")

#: Joints a soft region must stay clear of (articulations whose flesh is thin: hips, knees,
#: ankles, neck, collars, shoulders, elbows, wrists; SMPL indices).
ARTICULATIONS = (1, 2, 4, 5, 7, 8, 12, 13, 14, 16, 17, 18, 19, 20, 21)


@dataclass
class SimulationParams:
    """The simulation's parameters (docs/TRAINING.md gives the values used for the demo)."""

    #: Natural frequency (Hz) of the softest flesh and of the stiffest.
    soft_frequency: float = 5.0
    stiff_frequency: float = 30.0
    #: Damping ratios of the softest and of the stiffest flesh.
    soft_damping: float = 0.15
    stiff_damping: float = 1.0
    #: Neighbour spring stiffness, relative to the softest flesh's ``(2 pi f_soft)^2``.
    neighbour_stiffness: float = 1.0
    #: Damping ratio of the neighbour springs.
    neighbour_damping: float = 0.3
    #: Integration steps per frame.
    substeps: int = 4
    #: Softness map smoothing: Jacobi iterations of neighbour averaging over region borders.
    smoothing_iterations: int = 4
    #: Distances (m) from an articulation inside which flesh is stiffened (smoothstep r0..r1).
    joint_clearance: tuple = (0.03, 0.08)
    #: Use scipy's sparse matrix products when scipy is installed (else numpy's bincount).
    use_scipy: bool = True


def _smoothstep(x, a, b):
    t = np.clip((x - a) / (b - a), 0.0, 1.0)
    return t * t * (3 - 2 * t)


def mesh_edges(faces: np.ndarray) -> np.ndarray:
    """The unique undirected edges ``[E, 2]`` (``a < b``) of a triangle mesh."""
    f = np.asarray(faces, dtype=np.int64)
    e = np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]])
    e = np.sort(e, axis=1)
    e = e[e[:, 0] != e[:, 1]]
    return np.unique(e, axis=0)


class BodyRig:
    """What the simulation needs of a body, read through the binding: rest vertices (the shaped
    template of ``betas``), faces, edges, skinning influences, rest joints and joint names.

    Args:
        model: a :class:`dsnet.Model` (without dynamics is enough); None: the demo body.
        betas: the character's shape coefficients.
    """

    def __init__(self, model=None, betas=None):
        import dsnet

        self.model = model if model is not None else dsnet.Model()
        self.betas = np.zeros(0) if betas is None else np.asarray(betas, dtype=np.float64)
        ch = self.model.character(self.betas)
        ch.step(np.zeros(3 * self.model.num_joints), [0.0, 0.0, 0.0])
        #: Rest-pose vertices [V, 3] (shaped template, no pose correctives).
        self.rest = ch.shaped_template.astype(np.float64)
        #: Rest-pose joints [J, 3].
        self.rest_joints = ch.rest_joints.astype(np.float64)
        ch.close()
        self.faces = np.asarray(self.model.faces, dtype=np.int64)
        self.edges = mesh_edges(self.faces)
        joints, weights = self.model.skinning_weights()
        #: Skinning influences [V, K]: joint indices and weights.
        self.skin_joints = np.asarray(joints, dtype=np.int64)
        self.skin_weights = np.asarray(weights, dtype=np.float64)
        self.joint_names = list(self.model.joint_names)
        self.num_vertices = self.rest.shape[0]

    def dominant_joint(self) -> np.ndarray:
        """Each vertex's joint of largest skinning weight [V]."""
        return self.skin_joints[np.arange(self.num_vertices), self.skin_weights.argmax(1)]

    def neighbour_average(self, values: np.ndarray) -> np.ndarray:
        """Each vertex's mean of its mesh neighbours' ``values`` ([V] or [V, C])."""
        a, b = self.edges[:, 0], self.edges[:, 1]
        deg = np.bincount(a, minlength=self.num_vertices) + np.bincount(b, minlength=self.num_vertices)
        v = np.asarray(values, dtype=np.float64)
        out = np.zeros_like(v)
        np.add.at(out, a, v[b])
        np.add.at(out, b, v[a])
        return out / np.maximum(deg, 1).reshape((-1,) + (1,) * (v.ndim - 1))


def body_regions(rig: BodyRig) -> Dict[str, np.ndarray]:
    """Named vertex masks of an SMPL-skeleton body, from each vertex's dominant skinning joint
    and its rest position relative to that joint (front is +z):

    - ``belly``: spine1/spine2 in front of the spine; ``chest``: spine3 in front; ``back``:
      spine1..3 behind the spine;
    - ``buttocks``: pelvis or hips, behind the hip joints and no lower than 12 cm under them;
      ``hips``: the rest of the pelvis; ``thighs``: the rest of the hips;
    - ``shins`` (knees), ``feet`` (ankles, feet), ``neck``, ``head``, ``shoulders`` (collars),
      ``upper_arms`` (shoulders), ``forearms`` (elbows), ``hands`` (wrists, hands).

    Every vertex is in exactly one region.
    """
    dom = rig.dominant_joint()
    j = rig.rest_joints
    p = rig.rest
    front = p[:, 2] > j[dom, 2]
    hip_y = 0.5 * (j[1, 1] + j[2, 1])
    is_ = lambda *idx: np.isin(dom, idx)  # noqa: E731
    buttocks = is_(0, 1, 2) & (p[:, 2] < j[0, 2] - 0.02) & (p[:, 1] > hip_y - 0.12)
    regions = {
        "belly": is_(3, 6) & front,
        "chest": is_(9) & front,
        "back": is_(3, 6, 9) & ~front,
        "buttocks": buttocks,
        "hips": is_(0) & ~buttocks,
        "thighs": is_(1, 2) & ~buttocks,
        "shins": is_(4, 5),
        "feet": is_(7, 8, 10, 11),
        "neck": is_(12),
        "head": is_(15),
        "shoulders": is_(13, 14),
        "upper_arms": is_(16, 17),
        "forearms": is_(18, 19),
        "hands": is_(20, 21, 22, 23),
    }
    return regions


def softness_map(rig: BodyRig, params: Optional[SimulationParams] = None) -> np.ndarray:
    """Per-vertex softness in [0, 1] (1 soft): each region's base value (:data:`REGION_SOFTNESS`)
    smoothed over the region borders by ``smoothing_iterations`` neighbour averagings (except
    into the head, hands and feet, :data:`RIGID_REGIONS`, which keep their base value), then
    multiplied by ``smoothstep(r0, r1, d)``, ``d`` the vertex's rest distance to the nearest
    articulation joint (:data:`ARTICULATIONS`; ``joint_clearance`` = (r0, r1)): flesh near the
    joints and over the spine stays firm, the belly, chest, buttocks, thighs and upper arms are
    soft."""
    params = params or SimulationParams()
    regions = body_regions(rig)
    s = np.zeros(rig.num_vertices)
    for name, mask in regions.items():
        s[mask] = REGION_SOFTNESS[name]
    for _ in range(params.smoothing_iterations):
        s = 0.5 * s + 0.5 * rig.neighbour_average(s)
    for name in RIGID_REGIONS:
        s[regions[name]] = REGION_SOFTNESS[name]
    joints = rig.rest_joints[list(ARTICULATIONS)]
    d = np.linalg.norm(rig.rest[:, None, :] - joints[None, :, :], axis=2).min(1)
    r0, r1 = params.joint_clearance
    return np.clip(s * _smoothstep(d, r0, r1), 0.0, 1.0)


class _Solver:
    """Products with, and solves of, a constant sparse SPD matrix given as (rows, cols, vals):
    scipy's CSR product when scipy is installed and allowed, else numpy's bincount."""

    def __init__(self, n, rows, cols, vals, use_scipy: bool):
        self.n = n
        self.rows, self.cols, self.vals = rows, cols, vals
        self.diag = np.bincount(rows[rows == cols], weights=vals[rows == cols], minlength=n)
        self.csr = None
        if use_scipy:
            try:
                from scipy.sparse import csr_matrix
            except ImportError:
                return
            self.csr = csr_matrix((vals, (rows, cols)), shape=(n, n))

    def matvec(self, x: np.ndarray) -> np.ndarray:
        if self.csr is not None:
            return self.csr @ x
        out = np.empty_like(x)
        for c in range(x.shape[1]):
            out[:, c] = np.bincount(self.rows, weights=self.vals * x[self.cols, c], minlength=self.n)
        return out

    def solve(self, b: np.ndarray, x0: Optional[np.ndarray] = None, tol: float = 1e-10) -> np.ndarray:
        """``x`` with ``S x = b`` ([n, C]): Jacobi-preconditioned conjugate gradients, all
        columns at once, to a relative residual of ``tol`` (the step matrix is the identity
        plus O(h) terms, so a few iterations suffice)."""
        x = b / self.diag[:, None] if x0 is None else x0.copy()
        r = b - self.matvec(x)
        z = r / self.diag[:, None]
        p = z.copy()
        rz = np.einsum("ij,ij->j", r, z)
        bnorm = np.maximum(np.linalg.norm(b, axis=0), 1e-300)
        for self.iterations in range(500):
            if np.all(np.linalg.norm(r, axis=0) <= tol * bnorm):
                break
            q = self.matvec(p)
            alpha = rz / np.maximum(np.einsum("ij,ij->j", p, q), 1e-300)
            x += alpha * p
            r -= alpha * q
            z = r / self.diag[:, None]
            rz_new = np.einsum("ij,ij->j", r, z)
            p = z + (rz_new / np.maximum(rz, 1e-300)) * p
            rz = rz_new
        return x


@dataclass
class SimulationResult:
    """The output of :meth:`SoftTissueSimulator.simulate` (every array float32, frames first)."""

    #: Rest-pose dynamic offsets [F, V, 3] (metres): what DSNet predicts.
    offsets: np.ndarray
    #: Simulated minus skinned positions [F, V, 3] (world frame, metres).
    world_offsets: np.ndarray
    #: Skinned vertices without dynamics [F, V, 3] (translation included).
    skinned: np.ndarray
    fps: float = 60.0
    extra: dict = field(default_factory=dict)

    @property
    def vertices(self) -> np.ndarray:
        """The simulated surface [F, V, 3]: skinned plus the dynamic displacement."""
        return self.skinned + self.world_offsets


class SoftTissueSimulator:
    """The simulation of a body's flesh (see the module documentation).

    Args:
        model: a :class:`dsnet.Model` to pose (its dynamics, if any, are not used: a body-only
            model is made from the same body when needed); None: the demo body.
        betas: shape coefficients of the simulated character.
        params: :class:`SimulationParams`.
    """

    def __init__(self, model=None, betas=None, params: Optional[SimulationParams] = None):
        self.params = params or SimulationParams()
        self.rig = BodyRig(model, betas)
        p = self.params
        self.softness = softness_map(self.rig, p)
        s = self.softness
        freq = p.stiff_frequency ** (1 - s) * p.soft_frequency**s
        omega = 2 * np.pi * freq
        zeta = p.stiff_damping + (p.soft_damping - p.stiff_damping) * s
        #: Per-vertex spring stiffness (1/s², per unit mass) and damping (1/s).
        self.stiffness = omega**2
        self.damping = 2 * zeta * omega
        k_n = p.neighbour_stiffness * (2 * np.pi * p.soft_frequency) ** 2
        c_n = 2 * p.neighbour_damping * np.sqrt(k_n)
        n = self.rig.num_vertices
        e = self.rig.edges
        deg = np.bincount(e[:, 0], minlength=n) + np.bincount(e[:, 1], minlength=n)
        scale = 1.0 / deg.mean()
        rows = np.concatenate([e[:, 0], e[:, 1], np.arange(n)])
        cols = np.concatenate([e[:, 1], e[:, 0], np.arange(n)])
        lap = np.concatenate([-np.ones(2 * len(e)), deg.astype(np.float64)]) * scale
        self._lap = (rows, cols, lap)
        self._k_n, self._c_n = k_n, c_n

    def _step_operators(self, h: float):
        """The step matrix S = I + h/2 B + h²/4 A as a solver, and the product with A."""
        n = self.rig.num_vertices
        rows, cols, lap = self._lap
        diag = rows == cols
        a_vals = self._k_n * lap + np.where(diag, self.stiffness[rows], 0.0)
        b_vals = self._c_n * lap + np.where(diag, self.damping[rows], 0.0)
        s_vals = 0.5 * h * b_vals + 0.25 * h * h * a_vals + np.where(diag, 1.0, 0.0)
        solver = _Solver(n, rows, cols, s_vals, self.params.use_scipy)
        a_op = _Solver(n, rows, cols, a_vals, self.params.use_scipy)
        return solver, a_op.matvec

    def skin(self, poses, transl):
        """The skinned vertices [F, V, 3] and the per-vertex blended linear skinning parts
        [F, V, 3, 3] of a motion, posed by libdsnet without dynamics."""
        poses = np.asarray(poses, dtype=np.float64)
        transl = np.asarray(transl, dtype=np.float64)
        if poses.ndim != 2 or poses.shape[1] != 3 * self.rig.model.num_joints:
            raise ValueError(f"poses: expected [F, {3 * self.rig.model.num_joints}], got {list(poses.shape)}")
        if transl.shape != (poses.shape[0], 3):
            raise ValueError(f"transl: expected [{poses.shape[0]}, 3], got {list(transl.shape)}")
        ch = self.rig.model.character(self.rig.betas)
        f, n = poses.shape[0], self.rig.num_vertices
        skinned = np.empty((f, n, 3), np.float32)
        blended = np.empty((f, n, 3, 3), np.float32)
        jw = self.rig.skin_weights.astype(np.float32)
        for i in range(f):
            skinned[i] = ch.step(poses[i], transl[i])
            rot = ch.skinning_transforms[:, :3, :3]
            blended[i] = np.einsum("vk,vkab->vab", jw, rot[self.rig.skin_joints])
        ch.close()
        return skinned, blended

    def simulate(self, poses, transl, fps: float = 60.0, initial_offsets=None, initial_velocities=None) -> SimulationResult:
        """Simulates a motion: ``poses`` [F, 3 J] axis-angle, ``transl`` [F, 3] metres, at
        ``fps`` frames per second. The flesh starts at rest on the skinned surface moving with
        it (or with ``initial_offsets`` / ``initial_velocities`` [V, 3], world frame). Returns a
        :class:`SimulationResult`."""
        if not fps > 0:
            raise ValueError(f"fps must be positive, got {fps}")
        skinned, blended = self.skin(poses, transl)
        n = skinned.shape[1]
        u0 = None if initial_offsets is None else np.array(initial_offsets, dtype=np.float64).reshape(1, n, 3)
        v0 = None if initial_velocities is None else np.array(initial_velocities, dtype=np.float64).reshape(1, n, 3)
        world = self._integrate(skinned[None], fps, u0, v0)[0]
        return SimulationResult(offsets=self._to_rest(world, blended), world_offsets=world, skinned=skinned, fps=fps)

    def simulate_many(self, motions, fps: float = 60.0):
        """Simulates several motions ``[(poses, transl), ...]`` together (the solver's products
        are cheaper per column with more columns): the same results as :meth:`simulate` on each.
        Motions of different lengths are run to the longest, the shorter ones holding their
        last frame. Returns a list of :class:`SimulationResult`."""
        if not fps > 0:
            raise ValueError(f"fps must be positive, got {fps}")
        skins = [self.skin(p, t) for p, t in motions]
        longest = max(s.shape[0] for s, _ in skins)
        stack = np.stack([np.concatenate([s, np.repeat(s[-1:], longest - len(s), axis=0)]) for s, _ in skins])
        world = self._integrate(stack, fps, None, None)
        out = []
        for m, (s, b) in enumerate(skins):
            w = world[m, : len(s)]
            out.append(SimulationResult(offsets=self._to_rest(w, b), world_offsets=w, skinned=s, fps=fps))
        return out

    @staticmethod
    def _to_rest(world: np.ndarray, blended: np.ndarray) -> np.ndarray:
        """World-frame offsets [F, V, 3] mapped to the rest pose by the inverse blended skinning
        transforms [F, V, 3, 3]."""
        return np.linalg.solve(blended.astype(np.float64), world.astype(np.float64)[..., None])[..., 0].astype(np.float32)

    def _integrate(self, skinned: np.ndarray, fps: float, u0, v0) -> np.ndarray:
        """The world-frame offsets [M, F, V, 3] of M skinned sequences [M, F, V, 3]."""
        m, f, n = skinned.shape[:3]
        dt = 1.0 / fps
        h = dt / self.params.substeps
        solver, a_mv = self._step_operators(h)
        # Columns: (motion, coordinate) pairs, so one product serves every motion.
        cols = lambda x: x.transpose(1, 0, 2).reshape(n, 3 * m)  # noqa: E731  [M, V, 3] -> [V, 3M]
        u = np.zeros((n, 3 * m)) if u0 is None else cols(u0)
        v = np.zeros((n, 3 * m)) if v0 is None else cols(v0)
        world = np.empty((m, f, n, 3), np.float32)
        world[:, 0] = u.reshape(n, m, 3).transpose(1, 0, 2)
        vs_old = None
        for i in range(1, f):
            vs_new = cols((skinned[:, i].astype(np.float64) - skinned[:, i - 1]) / dt)
            if vs_old is not None:
                v -= vs_new - vs_old  # the skinned velocity's jump: an impulse on u'
            vs_old = vs_new
            for _ in range(self.params.substeps):
                # v - h A u - h/2 B v - h²/4 A v = 2 v - S v - h A u
                rhs = 2 * v - solver.matvec(v) - h * a_mv(u)
                v_new = solver.solve(rhs, x0=v)
                u = u + 0.5 * h * (v + v_new)
                v = v_new
            world[:, i] = u.reshape(n, m, 3).transpose(1, 0, 2)
        return world


def landing_response(signal, fps: float) -> Dict[str, float]:
    """The damped-oscillation measures of a region's offset after a landing (``signal``: one
    coordinate from the touch-down frame on, e.g. the belly's mean vertical offset): ``lag``
    (metres, the first downward peak, positive), ``period`` (seconds between the first two
    downward peaks), ``overshoot`` (the rebound between them over ``lag``), ``decay`` (the
    second downward peak over ``lag``) and ``residual`` (the largest magnitude from 1 s after
    touch-down on, over ``lag``). ValueError when the signal does not oscillate."""
    y = np.asarray(signal, dtype=np.float64)
    d = np.diff(y)
    ext = [i for i in range(1, len(y) - 1) if d[i - 1] * d[i] < 0]
    try:
        first = next(i for i in ext if y[i] < 0)
        rebound = next(i for i in ext if i > first and y[i] > 0)
        second = next(i for i in ext if i > rebound and y[i] < 0)
    except StopIteration:
        raise ValueError("the signal has no downward peak, rebound and second downward peak") from None
    lag = -y[first]
    late = y[int(round(fps)) :]
    return {
        "lag": float(lag),
        "period": (second - first) / fps,
        "overshoot": float(y[rebound] / lag),
        "decay": float(-y[second] / lag),
        "residual": float(np.abs(late).max() / lag) if late.size else 0.0,
    }
