"""The RAE M2129 S-inlet mandrel: exact analytic surface and its trimesh mesh.

Geometry (DESIGN.md section 3, reference/facts.md), in the duct's own formula
frame D (x along the duct, z in the plane of the bend):

- centreline ``c(s) = (s, 0, z_c(s))`` with ``z_c(s) = -(H/2)(1 - cos(pi s/L))``,
  ``0 <= s <= L``; ``s`` is the axial station of the RAE laws, 0 at the entry
  (throat) and L at the engine face;
- radius ``R(s) = R_t + (R_f - R_t) * (3(1-u)^4 - 4(1-u)^3 + 1)``, ``u = s/L``;
- circular sections normal to the centreline:
  ``X(s, phi) = c(s) + R(s) (cos(phi) n(s) + sin(phi) e_y)`` with
  ``n = (-z_c', 0, 1)/|c'|`` the in-plane normal, so ``(t, e_y, n)`` is right
  handed and ``X_s . X_phi = 0`` everywhere.

Every point, normal and tangent afpsim returns is in the mandrel frame M: the
formula frame shifted so that M's origin is on the rotation axis (parallel to
x, midway between the entry and exit centres, z = -H/2 in D) at mid-length.
``p_mandrel = p_duct - (L/2, 0, -H/2)``.

The analytic surface is the reference for points, normals, tangents and
curvature; the mesh is for MuJoCo, rerun and collision.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache
from typing import NamedTuple

import numpy as np
import trimesh
from numpy.typing import ArrayLike, NDArray

from afpsim.config import MandrelConfig
from afpsim.errors import ConfigError

FloatArray = NDArray[np.float64]

_E_Y = np.array([0.0, 1.0, 0.0])
MAX_MESH_FACES = 200_000
"""Most faces of the mandrel mesh: MuJoCo's STL decoder refuses more (and the mesh and recording grow with it)."""


class SurfaceDerivatives(NamedTuple):
    """Surface point and its partial derivatives, all in frame M [m, m/rad].

    Every field has shape ``(..., 3)`` matching the broadcast of (s, phi).
    """

    X: FloatArray
    X_s: FloatArray
    X_phi: FloatArray
    X_ss: FloatArray
    X_sphi: FloatArray
    X_phiphi: FloatArray


class SurfaceCurvature(NamedTuple):
    """Curvature at (s, phi) with the outward normal (convex => negative) [1/m].

    ``k_s`` and ``k_phi`` are the normal curvatures along X_s and X_phi,
    ``mean`` and ``gaussian`` the mean and Gaussian curvature, ``k1 <= k2`` the
    principal curvatures. Each field has the broadcast shape of (s, phi).
    """

    k_s: FloatArray
    k_phi: FloatArray
    mean: FloatArray
    gaussian: FloatArray
    k1: FloatArray
    k2: FloatArray


@dataclass(frozen=True)
class SDuct:
    """An S-duct mandrel defined by the RAE M2129 laws.

    Attributes:
        length_m: Axial length L [m].
        offset_m: Centreline offset H between entry and exit centres [m].
        throat_radius_m: Entry (throat) radius R_t [m].
        face_radius_m: Engine-face radius R_f [m].
    """

    length_m: float
    offset_m: float
    throat_radius_m: float
    face_radius_m: float

    def __post_init__(self) -> None:
        for name in ("length_m", "throat_radius_m", "face_radius_m"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0.0):
                raise ConfigError(f"mandrel {name} = {value!r} must be > 0")
        if not (math.isfinite(self.offset_m) and self.offset_m >= 0.0):
            raise ConfigError(f"mandrel offset_m = {self.offset_m!r} must be >= 0")
        s = np.linspace(0.0, self.length_m, 4001)
        ratio = self.radius(s) * np.abs(self.centreline_curvature(s))
        worst = int(np.argmax(ratio))
        if ratio[worst] >= 1.0:
            raise ConfigError(
                f"mandrel folds: tube radius {self.radius(s[worst]) * 1e3:.1f} mm >= centreline bend radius "
                f"{1e3 / abs(self.centreline_curvature(s[worst])):.1f} mm at s = {s[worst]:.3f} m; "
                "allowed: radius < bend radius (reduce mandrel.offset_ratio or the diameters)"
            )

    @classmethod
    def from_config(cls, cfg: MandrelConfig) -> SDuct:
        """Scale the published duct by ``cfg.scale`` (k = 3 gives L = 1.372 m)."""
        k = cfg.scale
        length = cfg.base_length_m * k
        return cls(
            length_m=length,
            offset_m=cfg.offset_ratio * length,
            throat_radius_m=0.5 * cfg.base_throat_diameter_m * k,
            face_radius_m=0.5 * cfg.base_face_diameter_m * k,
        )

    # ------------------------------------------------------------------ laws
    def _z(self, s: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
        """Centreline height in D and its first three s-derivatives."""
        h2 = 0.5 * self.offset_m
        w = math.pi / self.length_m
        c, sn = np.cos(w * s), np.sin(w * s)
        return -h2 * (1.0 - c), -h2 * w * sn, -h2 * w * w * c, h2 * w**3 * sn

    def radius(self, s: ArrayLike) -> FloatArray:
        """Section radius R(s) [m]."""
        return self._radius(np.asarray(s, dtype=float))[0]

    def _radius(self, s: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
        L = self.length_m
        dR = self.face_radius_m - self.throat_radius_m
        v = 1.0 - s / L
        rho = 3.0 * v**4 - 4.0 * v**3 + 1.0
        drho = 12.0 * (1.0 - v) * v**2  # d rho / du
        ddrho = 12.0 * v * (3.0 * v - 2.0)  # d2 rho / du2 = 12 (1-u)(1-3u)
        return self.throat_radius_m + dR * rho, dR * drho / L, dR * ddrho / L**2

    def centreline(self, s: ArrayLike) -> FloatArray:
        """Centreline point in M [m], shape ``(..., 3)``."""
        s = np.asarray(s, dtype=float)
        z = self._z(s)[0]
        return np.stack([s - 0.5 * self.length_m, np.zeros_like(s), z + 0.5 * self.offset_m], axis=-1)

    def centreline_curvature(self, s: ArrayLike) -> FloatArray:
        """Signed in-plane curvature of the centreline [1/m] (positive bends towards +n)."""
        s = np.asarray(s, dtype=float)
        _, z1, z2, _ = self._z(s)
        return z2 / (1.0 + z1**2) ** 1.5

    @property
    def min_bend_radius_m(self) -> float:
        """Smallest centreline bend radius [m] (inf for a straight duct)."""
        s = np.linspace(0.0, self.length_m, 4001)
        k = np.max(np.abs(self.centreline_curvature(s)))
        return math.inf if k == 0.0 else float(1.0 / k)

    # --------------------------------------------------------------- surface
    def derivatives(self, s: ArrayLike, phi: ArrayLike) -> SurfaceDerivatives:
        """Exact surface point and first and second partial derivatives.

        Args:
            s: Station(s) [m], any shape broadcastable with ``phi``.
            phi: Angle(s) round the section [rad].

        Returns:
            :class:`SurfaceDerivatives` in frame M, each ``(..., 3)``.
        """
        s, phi = np.broadcast_arrays(np.asarray(s, dtype=float), np.asarray(phi, dtype=float))
        z0, z1, z2, z3 = self._z(s)
        R, R1, R2 = self._radius(s)
        zero, one = np.zeros_like(s), np.ones_like(s)

        w = np.sqrt(1.0 + z1**2)
        w1 = z1 * z2 / w
        w2 = (z2**2 + z1 * z3 - w1**2) / w
        a = np.stack([-z1, zero, one], axis=-1)
        a1 = np.stack([-z2, zero, zero], axis=-1)
        a2 = np.stack([-z3, zero, zero], axis=-1)
        W, W1, W2 = w[..., None], w1[..., None], w2[..., None]
        n = a / W
        n1 = a1 / W - a * W1 / W**2
        n2 = a2 / W - 2.0 * a1 * W1 / W**2 - a * W2 / W**2 + 2.0 * a * W1**2 / W**3

        c = np.stack([s - 0.5 * self.length_m, zero, z0 + 0.5 * self.offset_m], axis=-1)
        c1 = np.stack([one, zero, z1], axis=-1)
        c2 = np.stack([zero, zero, z2], axis=-1)

        cp, sp = np.cos(phi)[..., None], np.sin(phi)[..., None]
        e_r = cp * n + sp * _E_Y
        e_phi = -sp * n + cp * _E_Y
        Rc, R1c, R2c = R[..., None], R1[..., None], R2[..., None]

        X = c + Rc * e_r
        X_s = c1 + R1c * e_r + Rc * cp * n1
        X_phi = Rc * e_phi
        X_ss = c2 + R2c * e_r + 2.0 * R1c * cp * n1 + Rc * cp * n2
        X_sphi = R1c * e_phi - Rc * sp * n1
        X_phiphi = -Rc * e_r
        return SurfaceDerivatives(X, X_s, X_phi, X_ss, X_sphi, X_phiphi)

    def metric(self, s: float, phi: float) -> tuple[float, float, float, float]:
        """First fundamental form at one point: ``E, G, E_phi, G_s`` [m^2, m^2, m^2/rad, m].

        Closed form for scalar calls (an ODE right-hand side evaluates it
        thousands of times per course; :meth:`derivatives` costs ~100 us a
        call). With sections normal to the centreline,
        ``dn/ds = -(z_c''/w^2) t_c`` (``w = |c'|``), so
        ``X_s = (w - R z_c'' cos(phi) / w^2) t_c + R' e_r`` and ``X_phi = R e_phi``.
        """
        s_arr = np.asarray(s, dtype=np.float64)
        _, z1a, z2a, _ = self._z(s_arr)
        Ra, R1a, _ = self._radius(s_arr)
        z1, z2, R, R1 = float(z1a), float(z2a), float(Ra), float(R1a)
        w2 = 1.0 + z1 * z1
        bend = R * z2 / w2
        axial = math.sqrt(w2) - bend * math.cos(phi)
        return axial * axial + R1 * R1, R * R, 2.0 * axial * bend * math.sin(phi), 2.0 * R * R1

    def metric_arrays(self, s: ArrayLike, phi: ArrayLike) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
        """:meth:`metric` vectorised: ``E, G, E_phi, G_s``, each of the broadcast shape of (s, phi).

        The laws of s are evaluated on ``s`` as given, so a column of stations
        against a row of angles costs one evaluation per station.
        """
        s_arr, phi_arr = np.asarray(s, dtype=float), np.asarray(phi, dtype=float)
        shape = np.broadcast_shapes(s_arr.shape, phi_arr.shape)
        _, z1, z2, _ = self._z(s_arr)
        R, R1, _ = self._radius(s_arr)
        w2 = 1.0 + z1 * z1
        bend = R * z2 / w2
        axial = np.sqrt(w2) - bend * np.cos(phi_arr)
        E, G, E_phi, G_s = axial * axial + R1 * R1, R * R, 2.0 * axial * bend * np.sin(phi_arr), 2.0 * R * R1
        if s_arr.shape != shape or phi_arr.shape != shape:
            E, G, E_phi, G_s = (np.broadcast_to(a, shape) for a in (E, G, E_phi, G_s))
        return E, G, E_phi, G_s

    def point(self, s: ArrayLike, phi: ArrayLike) -> FloatArray:
        """Surface point X(s, phi) in M [m], shape ``(..., 3)``."""
        s, phi = np.broadcast_arrays(np.asarray(s, dtype=float), np.asarray(phi, dtype=float))
        R = self._radius(s)[0][..., None]
        _, z1, _, _ = self._z(s)
        w = np.sqrt(1.0 + z1**2)[..., None]
        n = np.stack([-z1, np.zeros_like(s), np.ones_like(s)], axis=-1) / w
        e_r = np.cos(phi)[..., None] * n + np.sin(phi)[..., None] * _E_Y
        return self.centreline(s) + R * e_r

    def tangents(self, s: ArrayLike, phi: ArrayLike) -> tuple[FloatArray, FloatArray]:
        """Partial derivatives X_s [m/m] and X_phi [m/rad] in M, each ``(..., 3)``."""
        d = self.derivatives(s, phi)
        return d.X_s, d.X_phi

    def normal(self, s: ArrayLike, phi: ArrayLike) -> FloatArray:
        """Outward unit surface normal in M, shape ``(..., 3)``."""
        d = self.derivatives(s, phi)
        return _unit(np.cross(d.X_s, d.X_phi))

    def curvature(self, s: ArrayLike, phi: ArrayLike) -> SurfaceCurvature:
        """Normal, mean, Gaussian and principal curvatures at (s, phi) [1/m]."""
        d = self.derivatives(s, phi)
        N = _unit(np.cross(d.X_s, d.X_phi))
        E = np.einsum("...i,...i", d.X_s, d.X_s)
        G = np.einsum("...i,...i", d.X_phi, d.X_phi)
        e = np.einsum("...i,...i", d.X_ss, N)
        f = np.einsum("...i,...i", d.X_sphi, N)
        g = np.einsum("...i,...i", d.X_phiphi, N)
        k_s, k_phi = e / E, g / G
        mean = 0.5 * (k_s + k_phi)
        gaussian = (e * g - f * f) / (E * G)
        disc = np.sqrt(np.maximum(mean**2 - gaussian, 0.0))
        return SurfaceCurvature(k_s, k_phi, mean, gaussian, mean - disc, mean + disc)

    def project(
        self, p_mandrel: ArrayLike, s_guess: ArrayLike, phi_guess: ArrayLike, iterations: int = 20
    ) -> tuple[FloatArray, FloatArray, FloatArray]:
        """Closest surface point to each point, by Newton's method from a guess.

        Args:
            p_mandrel: Points in M [m], shape ``(n, 3)``.
            s_guess: Initial stations [m], shape ``(n,)``.
            phi_guess: Initial angles [rad], shape ``(n,)``.
            iterations: Newton steps (quadratic convergence; 20 is ample).

        Returns:
            ``(s, phi, signed_distance)``: the foot point parameters and the
            distance along the outward normal [m] (positive outside).
        """
        p = np.asarray(p_mandrel, dtype=float)
        s = np.array(s_guess, dtype=float)
        phi = np.array(phi_guess, dtype=float)
        for _ in range(iterations):
            d = self.derivatives(s, phi)
            r = d.X - p
            gs = np.einsum("...i,...i", r, d.X_s)
            gp = np.einsum("...i,...i", r, d.X_phi)
            hss = np.einsum("...i,...i", d.X_s, d.X_s) + np.einsum("...i,...i", r, d.X_ss)
            hsp = np.einsum("...i,...i", d.X_s, d.X_phi) + np.einsum("...i,...i", r, d.X_sphi)
            hpp = np.einsum("...i,...i", d.X_phi, d.X_phi) + np.einsum("...i,...i", r, d.X_phiphi)
            det = hss * hpp - hsp * hsp
            s = s - (hpp * gs - hsp * gp) / det
            phi = phi - (hss * gp - hsp * gs) / det
        d = self.derivatives(s, phi)
        N = _unit(np.cross(d.X_s, d.X_phi))
        return s, phi, np.einsum("...i,...i", p - d.X, N)

    # ------------------------------------------------------------------ mesh
    def _quad_error_bound(self, n_sections: int, n_around: int) -> float:
        """Second-order estimate of the largest triangle-to-surface distance [m].

        Uses the largest second-form coefficients anywhere, so it is an upper
        estimate of the chord error along either diagonal of a grid cell.
        """
        e, f, g = _second_form_bounds(self)
        ds = self.length_m / (n_sections - 1)
        dphi = 2.0 * math.pi / n_around
        return (e * ds**2 + 2.0 * f * ds * dphi + g * dphi**2) / 8.0

    def mesh_counts(self, chordal_error_m: float) -> tuple[int, int]:
        """Smallest (n_sections, n_around) whose estimated chordal error is below the bound.

        The second-order estimate is kept at 80 % of the bound; the mesh tests
        check the real distance by dense sampling.
        """
        target = 0.8 * chordal_error_m
        r_max = max(self.throat_radius_m, self.face_radius_m)
        n_around = max(8, math.ceil(math.pi / math.acos(1.0 - 0.5 * target / r_max)))
        n_sections = 2
        while self._quad_error_bound(n_sections, n_around) > target:
            if self._quad_error_bound(n_sections * 2, n_around) > target:
                if n_sections > 1_000_000:
                    raise ConfigError(f"mandrel.chordal_error_m = {chordal_error_m!r} needs too fine a mesh")
                n_sections *= 2
                n_around = math.ceil(n_around * 1.05)
                continue
            lo, hi = n_sections, n_sections * 2
            while hi - lo > 1:
                mid = (lo + hi) // 2
                if self._quad_error_bound(mid, n_around) > target:
                    lo = mid
                else:
                    hi = mid
            n_sections = hi
        return n_sections, n_around

    def mesh_grid(
        self, chordal_error_m: float, n_sections: int = 0, n_around: int = 0
    ) -> tuple[FloatArray, FloatArray]:
        """Stations ``(n_sections,)`` [m] and angles ``(n_around,)`` [rad] of the mesh vertices.

        Raises:
            ConfigError: if explicit counts are too few for the chordal error.
        """
        auto_s, auto_p = self.mesh_counts(chordal_error_m)
        ns = n_sections or auto_s
        na = n_around or auto_p
        if ns < 2 or na < 8:
            raise ConfigError(
                f"mandrel.n_sections = {ns} / mandrel.n_around = {na} are too few; "
                "allowed: n_sections >= 2, n_around >= 8, or 0 for automatic"
            )
        if (n_sections or n_around) and self._quad_error_bound(ns, na) > chordal_error_m:
            raise ConfigError(
                f"mandrel.n_sections = {ns}, mandrel.n_around = {na} are too few for mandrel.chordal_error_m = "
                f"{chordal_error_m:g} m (estimated {self._quad_error_bound(ns, na):.3g} m); "
                f"allowed: n_sections >= {auto_s} with n_around >= {auto_p}, or 0 for automatic"
            )
        faces = mesh_face_count(ns, na)
        if faces > MAX_MESH_FACES:
            counts = f"{ns} sections x {na} around"
            if n_sections or n_around:
                allowed = f"fewer mandrel.n_sections / mandrel.n_around ({counts} now)"
            else:
                allowed = f"mandrel.chordal_error_m >= {1.005 * self.finest_chordal_error():.3g} m ({counts} now)"
            raise ConfigError(
                f"mandrel.chordal_error_m = {chordal_error_m:g} m needs {faces} mesh faces; allowed: at most "
                f"{MAX_MESH_FACES} (MuJoCo's STL limit): {allowed}"
            )
        s = np.linspace(0.0, self.length_m, ns)
        phi = np.linspace(-math.pi, math.pi, na, endpoint=False)
        return s, phi

    def finest_chordal_error(self) -> float:
        """The smallest chordal error [m] whose automatic mesh has at most :data:`MAX_MESH_FACES` faces."""
        lo, hi = 1.0e-9, 1.0e-2  # log-bisection on the face count, which falls as the error grows
        for _ in range(60):
            mid = math.sqrt(lo * hi)
            if mesh_face_count(*self.mesh_counts(mid)) > MAX_MESH_FACES:
                lo = mid
            else:
                hi = mid
        return hi

    def mesh(self, chordal_error_m: float, n_sections: int = 0, n_around: int = 0) -> trimesh.Trimesh:
        """Watertight, outward-wound triangle mesh of the capped duct in M [m].

        Wall vertices lie exactly on the analytic surface on a (station x angle)
        grid; each end is closed by a planar fan (the end sections are planes
        x = +-L/2 because the centreline is level there). The wall faces come
        first: ``2 * (n_sections - 1) * n_around`` of them, then the caps.
        """
        s, phi = self.mesh_grid(chordal_error_m, n_sections, n_around)
        ns, na = len(s), len(phi)
        wall = self.point(s[:, None], phi[None, :]).reshape(-1, 3)
        centres = self.centreline(np.array([s[0], s[-1]]))
        vertices = np.vstack([wall, centres])

        i = np.arange(ns - 1)[:, None]
        j = np.arange(na)[None, :]
        a = i * na + j
        b = (i + 1) * na + j
        c = (i + 1) * na + (j + 1) % na
        d = i * na + (j + 1) % na
        faces_wall = np.concatenate([np.stack([a, b, c], -1).reshape(-1, 3), np.stack([a, c, d], -1).reshape(-1, 3)])
        jj = np.arange(na)
        entry = np.stack([np.full(na, ns * na), jj, (jj + 1) % na], -1)
        exit_ = np.stack([np.full(na, ns * na + 1), (ns - 1) * na + (jj + 1) % na, (ns - 1) * na + jj], -1)
        faces = np.vstack([faces_wall, entry, exit_])
        return trimesh.Trimesh(vertices=vertices, faces=faces, process=False, validate=False)

    def mesh_face_params(
        self, chordal_error_m: float, n_sections: int = 0, n_around: int = 0
    ) -> tuple[FloatArray, FloatArray]:
        """(s, phi) of the three vertices of every wall face, shapes ``(n_wall, 3)``.

        Matches the face order of :meth:`mesh`; angles are unwrapped within a
        face so that barycentric interpolation gives a good projection guess.
        """
        s, phi = self.mesh_grid(chordal_error_m, n_sections, n_around)
        ns, na = len(s), len(phi)
        dphi = 2.0 * math.pi / na
        i = np.arange(ns - 1)[:, None] * np.ones((1, na), dtype=int)
        j = np.ones((ns - 1, 1), dtype=int) * np.arange(na)[None, :]
        s0, s1 = s[i], s[i + 1]
        p0 = phi[j]
        p1 = p0 + dphi
        tri1_s = np.stack([s0, s1, s1], -1).reshape(-1, 3)
        tri1_p = np.stack([p0, p0, p1], -1).reshape(-1, 3)
        tri2_s = np.stack([s0, s1, s0], -1).reshape(-1, 3)
        tri2_p = np.stack([p0, p1, p1], -1).reshape(-1, 3)
        return np.vstack([tri1_s, tri2_s]), np.vstack([tri1_p, tri2_p])


def mesh_face_count(n_sections: int, n_around: int) -> int:
    """Faces of the capped mesh on an ``n_sections x n_around`` grid: the wall's two per cell and the two cap fans."""
    return 2 * (n_sections - 1) * n_around + 2 * n_around


@lru_cache(maxsize=32)
def _second_form_bounds(duct: SDuct) -> tuple[float, float, float]:
    """Largest |e|, |f|, |g| of the second fundamental form over the surface [m]."""
    s = np.linspace(0.0, duct.length_m, 401)[:, None]
    phi = np.linspace(-math.pi, math.pi, 181)[None, :]
    d = duct.derivatives(s, phi)
    N = _unit(np.cross(d.X_s, d.X_phi))
    e = np.abs(np.einsum("...i,...i", d.X_ss, N))
    f = np.abs(np.einsum("...i,...i", d.X_sphi, N))
    g = np.abs(np.einsum("...i,...i", d.X_phiphi, N))
    return float(e.max()), float(f.max()), float(g.max())


def _unit(v: FloatArray) -> FloatArray:
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


def stl_bytes(mesh: trimesh.Trimesh) -> bytes:
    """The mesh as binary STL (compact, and read by MuJoCo, rerun and CAD tools)."""
    data: bytes = trimesh.exchange.stl.export_stl(mesh)
    return data
