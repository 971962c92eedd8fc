r"""The four fibre families of the wall (paper Sec. 2.3, Fig. 1), from the centreline frame.

    l          longitudinal smooth muscle = the centreline tangent t(s)
    c          circumferential smooth muscle = t x e_r (around the centreline)
    n          radial direction, n = l x c, completes the right-handed frame
    d1, d2     submucosal collagen in the l-c plane at +-omega from c:
               d_{1,2} = cos(omega) c +- sin(omega) l

The centreline frame is sampled at the nodes of a P1 vector space (exact there) and carried
between the nodes by the P1 interpolant; at every quadrature point the interpolated l and c
are made orthonormal again by Gram-Schmidt,

    l = l_h / |l_h|,   c = (c_h - (c_h . l) l) / |c_h - (c_h . l) l|,   n = l x c,

so the frame is exactly orthonormal wherever the forms use it (the explicit inverse of F_a
in :mod:`kinematics` relies on that). On a slab (a flattened patch of wall) the frame is
uniform: l = x, c = y, n = z.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import ufl
from dolfinx import fem

from parallel_gut import compat


@dataclass
class Fibres:
    """Unit fibre directions as UFL expressions, and the nodal fields behind them."""
    l: object
    c: object
    n: object
    d1: object
    d2: object
    nodal_l: object = None  # P1 vector Functions (for output), None for uniform fibres
    nodal_c: object = None

    @property
    def frame(self):
        """The orthonormal frame (l, c, n) in which F_a is diagonal."""
        return (self.l, self.c, self.n)

    def families(self):
        """(name, direction) of the four families entering Psi_aniso."""
        return (("l", self.l), ("c", self.c), ("d1", self.d1), ("d2", self.d2))


def orthonormal_frame(l_raw, c_raw):
    """(l, c, n): Gram-Schmidt on the raw longitudinal and circumferential vectors."""
    l = l_raw / ufl.sqrt(ufl.dot(l_raw, l_raw))
    c_perp = c_raw - ufl.dot(c_raw, l) * l
    c = c_perp / ufl.sqrt(ufl.dot(c_perp, c_perp))
    return l, c, ufl.cross(l, c)


def _with_collagen(l, c, n, omega_rad, nodal_l=None, nodal_c=None) -> Fibres:
    cos_w, sin_w = float(np.cos(omega_rad)), float(np.sin(omega_rad))
    return Fibres(l=l, c=c, n=n, d1=cos_w * c + sin_w * l, d2=cos_w * c - sin_w * l,
                  nodal_l=nodal_l, nodal_c=nodal_c)


def from_centreline(domain, omega_deg: float) -> Fibres:
    """Fibres of ``domain`` (a :class:`geometry.Domain`) from its centreline frame.

    A slab is a flattened patch of wall, not a tube (its centreline runs through the
    material, where the circumferential direction is undefined): there l = +x (along s),
    c = +y (across) and n = +z (through the thickness)."""
    if domain.kind == "slab":
        return uniform((1.0, 0.0, 0.0), (0.0, 1.0, 0.0), omega_deg)
    V = compat.function_space(domain.mesh, "Lagrange", 1, (3,))
    nodes = V.tabulate_dof_coordinates()          # owned + ghost nodes: no scatter needed
    where = domain.centreline.locate(nodes)
    nodal_l = fem.Function(V, name="fibre_l")
    nodal_c = fem.Function(V, name="fibre_c")
    nodal_l.x.array[:] = where["tangent"].ravel()
    nodal_c.x.array[:] = where["circumferential"].ravel()
    l, c, n = orthonormal_frame(nodal_l, nodal_c)
    return _with_collagen(l, c, n, np.deg2rad(omega_deg), nodal_l, nodal_c)


def uniform(l_dir, c_dir, omega_deg: float) -> Fibres:
    """Spatially constant fibres (homogeneous test problems). ``l_dir`` and ``c_dir`` need
    not be unit or orthogonal: the frame is orthonormalised here, once."""
    l = np.asarray(l_dir, dtype=float) / np.linalg.norm(l_dir)
    c = np.asarray(c_dir, dtype=float) - np.dot(c_dir, l) * l
    c /= np.linalg.norm(c)
    n = np.cross(l, c)
    return _with_collagen(*(ufl.as_vector([float(v) for v in a]) for a in (l, c, n)),
                          np.deg2rad(omega_deg))
