"""The field file of a run: which Functions it holds, on which space, under which names.

Built only for a run that writes fields (``output.fields``): a run without them builds,
interpolates and measures nothing here. :class:`parallel_gut.io.output.RunOutput` writes
what :meth:`FieldSet.files` lists; :meth:`FieldSet.update` refreshes it from the models'
state at each output (after the recorder's ``update_outputs``). docs/paraview.md is the
reader's guide.

Format (``output.format``): ``xdmf`` writes ``fields.xdmf`` (+ ``.h5``), every point field
at P1 -- XDMF holds vertex values only (docs/compat.md). ``vtx`` writes the ADIOS2 folder
``fields.bp`` with the point fields at the displacement's own degree (P2 for ``P2-P1``; the
P1 fields are interpolated, exactly), and the zone field in ``zones.bp``: a VTX file holds one
element only. ``auto`` is ``vtx`` where dolfinx has a VTXWriter (0.9), else ``xdmf``; ``vtx``
where it has none is a :class:`~parallel_gut.config.ConfigError` when the scene is built.

The fields (units), each only in the scenes that have its model:

* ``smc_potential`` [-]: the EP's SMC potential u_s;
* ``displacement`` [cm];
* ``pressure`` [kPa]: the paper's hydrostatic pressure p_paper = p + 2 mu J_a
  (:mod:`parallel_gut.mechanics.pressure`), the quantity and the name of probes.csv's
  ``<probe>.pressure`` columns. At the nodes: p, and J_a from the nodal active strains, as the
  probes take them; mu that of the node's zone (:meth:`~parallel_gut.mesh.domain.Domain
  .zone_of_points`: on a boundary between zones, the zone listed later, as for the
  contractility), where the probes take the mu of the cell that holds the point -- the two
  agree inside a zone to interpolation accuracy, and p_paper jumps across a zone boundary,
  which a continuous field cannot;
* ``p_lagrange`` [kPa]: the mechanics' pressure unknown p (0 in a relaxed wall in every zone);
* ``contact_pressure`` [kPa]: the penalty's contact pressure at the contact points (>= 0),
  0 off the contact surfaces; ``contact_gap`` [cm]: the signed gap g of the contact points
  that have a partner within the search radius, 0 elsewhere; ``contact_paired`` [0/1]: 1 at
  those points -- the mask under which ``contact_gap`` means something. Both at the last
  contact search (the state the solve ended on); every pair of a
  :class:`~parallel_gut.contact.self_contact.ContactPairs` (e.g. the hernia's closed lumen)
  on its own surfaces;
* ``zone`` [-]: DG0, the zone id of each cell (:data:`parallel_gut.mesh.tags.ZONE_ID`), the
  cells the material's zone parameters are set on.
"""
from __future__ import annotations

import numpy as np
from dolfinx import fem

from parallel_gut import compat
from parallel_gut.config import ConfigError, ZONE_KINDS
from parallel_gut.mechanics import pressure
from parallel_gut.mesh.tags import ZONE_ID

#: the file names of each format
XDMF_FILE, VTX_FILE, VTX_ZONE_FILE = "fields.xdmf", "fields.bp", "zones.bp"


def resolve_format(requested: str) -> str:
    """``output.format`` -> 'xdmf' or 'vtx' on this dolfinx (module docstring); raises
    ConfigError for 'vtx' where dolfinx cannot write it."""
    if requested == "vtx" and not compat.has_vtx():
        raise ConfigError(f"output.format: 'vtx' needs a dolfinx with ADIOS2 (VTXWriter; "
                          f"dolfinx {compat.DOLFINX_VERSION} here has none): use 'xdmf' or "
                          "'auto'")
    if requested == "auto":
        return "vtx" if compat.has_vtx() else "xdmf"
    return requested


def _interpolated(name: str, source, space) -> tuple:
    """A Function ``name`` on ``space`` and the update that interpolates ``source`` into it."""
    target = fem.Function(space, name=name)
    return target, lambda: target.interpolate(source)


class FieldSet:
    """The Functions of one run's field file (see the module docstring)."""

    def __init__(self, cfg, domain, ep=None, mechanics=None, contact=None):
        self.format = resolve_format(cfg.output.format)
        mesh = domain.mesh
        self.degree = mechanics.spaces.degree_u if (mechanics is not None
                                                   and self.format == "vtx") else 1
        self.scalar = compat.function_space(mesh, "Lagrange", self.degree)
        self.point, self._updates = [], []      # point fields, their refresh calls
        if ep is not None:
            self._add(*_interpolated("smc_potential", ep.smc_potential, self.scalar))
        if mechanics is not None:
            vector = compat.function_space(mesh, "Lagrange", self.degree, (3,))
            self._add(*_interpolated("displacement", mechanics.displacement, vector))
            self._paper_pressure(domain, mechanics)
            self._add(*_interpolated("p_lagrange", mechanics.pressure, self.scalar))
        if contact is not None:
            self._contact_fields(domain.mesh, contact, mechanics.spaces.degree_u)
        self.zone = self._zone_field(domain)

    def _add(self, function, update) -> None:
        self.point.append(function)
        self._updates.append(update)

    def _paper_pressure(self, domain, mechanics) -> None:
        """``pressure`` = p + 2 mu J_a at the nodes (module docstring)."""
        p, gamma_l, gamma_c = (fem.Function(self.scalar) for _ in range(3))
        table = mechanics.cfg.material
        mu_of_zone = np.zeros(max(ZONE_ID.values()) + 1)
        for kind in ZONE_KINDS:
            mu_of_zone[ZONE_ID[kind]] = getattr(table, kind).mu_kPa
        mu = mu_of_zone[domain.zone_of_points(self.scalar.tabulate_dof_coordinates())]
        paper = fem.Function(self.scalar, name="pressure")
        activation, law = mechanics.activation, mechanics.cfg.activation

        def update():
            p.interpolate(mechanics.pressure)
            gamma_l.interpolate(activation.gamma_l)
            gamma_c.interpolate(activation.gamma_c)
            Ja = pressure.energy_active_volume_ratio(gamma_l.x.array, gamma_c.x.array, law)
            paper.x.array[:] = pressure.paper_pressure(p.x.array, mu, Ja)
        self._add(paper, update)

    def _contact_fields(self, mesh, contact, degree: int) -> None:
        """``contact_pressure``, ``contact_gap``, ``contact_paired`` (module docstring), from
        the contact points that ``contact.surface_data(s)`` lists, s < ``n_surfaces``: nodes
        of the displacement space ``contact.V``, of degree ``degree``."""
        V = contact.V
        # the output space itself where the degrees agree (one space, one dof numbering)
        on_points = self.scalar if degree == self.degree else \
            compat.function_space(mesh, "Lagrange", degree)
        # a contact point is a node (block) of V; its dof in the scalar space of V's degree
        nodes = V.dofmap.index_map
        node_to_dof = np.full(nodes.size_local + nodes.num_ghosts, -1, dtype=np.int64)
        node_to_dof[compat.as_array2d(V.dofmap.list).ravel()] = \
            compat.as_array2d(on_points.dofmap.list).ravel()
        names = ("contact_pressure", "contact_gap", "contact_paired")
        raw = [fem.Function(on_points, name=n) for n in names]
        if degree == self.degree:
            out = raw
        else:                    # P2 contact points, P1 output: the vertex values
            out = [fem.Function(self.scalar, name=n) for n in names]

        def update():
            press, gap, paired = (f.x.array for f in raw)
            for a in (press, gap, paired):
                a[:] = 0.0
            for s in range(contact.n_surfaces):
                data = contact.surface_data(s)
                dofs = node_to_dof[data["nodes"]]
                np.maximum.at(press, dofs, data["pressure"])
                gap[dofs[data["paired"]]] = data["gap"][data["paired"]]
                paired[dofs[data["paired"]]] = 1.0
            for f, o in zip(raw, out):
                f.x.scatter_forward()
                if o is not f:
                    o.interpolate(f)
        for f in out:
            self.point.append(f)
        self._updates.append(update)

    @staticmethod
    def _zone_field(domain) -> fem.Function:
        """DG0 ``zone``: each cell's zone id, set as the material sets its zone parameters
        (healthy where a cell has no tag)."""
        space = compat.function_space(domain.mesh, "DG", 0)
        zone = fem.Function(space, name="zone")
        zone.x.array[:] = ZONE_ID["healthy"]
        cell_dof = compat.as_array2d(space.dofmap.list)[:, 0]
        if domain.cell_tags is not None:
            for kind in ZONE_KINDS[1:]:
                zone.x.array[cell_dof[domain.cell_tags.find(ZONE_ID[kind])]] = ZONE_ID[kind]
        return zone

    def files(self) -> dict:
        """{file name: the Functions it holds} for :meth:`RunOutput.open_fields`."""
        if self.format == "vtx":
            return {VTX_FILE: list(self.point), VTX_ZONE_FILE: [self.zone]}
        return {XDMF_FILE: [*self.point, self.zone]}

    def update(self) -> None:
        """Refresh every field from the models' current state (the mechanics synchronised:
        ``Mechanics.update_outputs``); collective."""
        for refresh in self._updates:
            refresh()
