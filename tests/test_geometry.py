"""The U-tube: every tag present, areas and volumes equal to the exact ones within the
faceting error of the mesh; the centreline frame is orthonormal and s is arc length; one
geometry meshes to one mesh."""
import numpy as np
import pytest
import ufl
from dolfinx import fem
from mpi4py import MPI

from parallel_gut import compat
from parallel_gut.mesh import build, centreline, tags
from parallel_gut.config import GeometryConfig, TubeGeometry, Zone

TUBE = TubeGeometry(mesh_size_cm=0.4, contact_mesh_size_cm=0.3)
ZONES = [Zone("pre_strangulation", 2.0, 4.0), Zone("strangulation", 4.0, 5.5),
         Zone("adhesion", 12.0, 13.0)]


def exact_measures(t: TubeGeometry, line):
    ro, ri = t.outer_radius_cm, t.outer_radius_cm - t.wall_thickness_cm
    annulus = np.pi * (ro**2 - ri**2)
    frac = 2 * t.contact_half_angle_deg / 360.0
    contact = frac * 2 * np.pi * ro * t.limb_length_cm
    # Pappus: lateral area of a swept circle = circumference x centreline length
    outer = 2 * np.pi * ro * line.length - 2 * contact
    zone_len = {"pre_strangulation": 2.0, "strangulation": 1.5, "adhesion": 1.0}
    volumes = {k: annulus * v for k, v in zone_len.items()}
    volumes["healthy"] = annulus * (line.length - sum(zone_len.values()))
    areas = {"end_proximal": annulus, "end_distal": annulus, "contact_1": contact,
             "contact_2": contact, "outer": outer, "lumen": 2 * np.pi * ri * line.length}
    return areas, volumes


@pytest.mark.mpi
def test_u_tube_tags_areas_and_volumes():
    comm = MPI.COMM_WORLD
    cfg = GeometryConfig(tube=TUBE, zones=ZONES)
    domain = build(cfg, comm, use_cache=False)  # the gmsh path, on every size
    mesh = domain.mesh
    areas, volumes = exact_measures(TUBE, domain.centreline)
    ds = ufl.Measure("ds", domain=mesh, subdomain_data=domain.facet_tags)
    dx = ufl.Measure("dx", domain=mesh, subdomain_data=domain.cell_tags)
    one = fem.Constant(mesh, 1.0)
    # Faceting: a chord polygon with edge h on a circle of radius R loses ~ h^2/(12 R^2)
    # of the area; allow 2 % (the coarse mesh has h/R ~ 0.4).
    for tag, name in tags.FACET_NAMES.items():
        area = comm.allreduce(fem.assemble_scalar(fem.form(one * ds(tag))), op=MPI.SUM)
        assert area == pytest.approx(areas[name], rel=0.02), name
    for kind, zone in tags.ZONE_ID.items():
        vol = comm.allreduce(fem.assemble_scalar(fem.form(one * dx(zone))), op=MPI.SUM)
        assert vol == pytest.approx(volumes[kind], rel=0.02), kind
    # Contact surfaces face each other: their normals point at the other limb.
    n = ufl.FacetNormal(mesh)
    ex = ufl.as_vector([1.0, 0.0, 0.0])
    for tag, sign in ((tags.CONTACT_1, 1.0), (tags.CONTACT_2, -1.0)):
        flux = comm.allreduce(fem.assemble_scalar(fem.form(ufl.dot(n, ex) * ds(tag))), op=MPI.SUM)
        assert sign * flux > 0.8 * areas["contact_1"] * np.sin(np.deg2rad(60)) / np.deg2rad(60)


def test_centreline_frame_and_arc_length():
    line = centreline.u_tube(8.0, 2.6, 1.0)
    assert line.length == pytest.approx(16.0 + np.pi * 1.0 + 0.6)
    s = np.linspace(0, line.length, 301)
    pts = line.point(s)
    # s is arc length: chord lengths of a fine sampling add up to the length
    assert np.sum(np.linalg.norm(np.diff(pts, axis=0), axis=1)) == pytest.approx(line.length, rel=1e-4)
    rng = np.random.default_rng(1)
    offsets = rng.normal(size=(301, 3)) * 0.3
    where = line.locate(pts + np.cross(line.locate(pts)["tangent"], offsets))
    assert np.allclose(where["s"], s, atol=1e-9)
    frame = np.stack([where["tangent"], where["radial"], where["circumferential"]], axis=1)
    assert np.allclose(np.einsum("nij,nkj->nik", frame, frame), np.eye(3), atol=1e-12)
    # theta = pi/2 points from each limb at the other
    a = line.locate(np.array([[-1.3 + 0.5, 4.0, 0.0], [1.3 - 0.5, 4.0, 0.0]]))
    assert np.allclose(a["theta"], np.pi / 2) and np.allclose(a["r"], 0.5)


def test_a_zone_claims_the_nodes_on_its_ends_whatever_their_round_off():
    """The mesh has node layers on the zone ends, and their coordinates differ in the last
    bits between partitions (y = 5.0 on one rank count, 5.000000000000001 on another, seen
    on the adhesion band): a node's zone, which sets its contractility and whether it is
    tied, must not follow them. Both ends, perturbed by a few ulps either way, are in the
    zone; a point 1e-6 cm outside is not."""
    from parallel_gut.mesh.domain import Domain
    cfg = GeometryConfig(tube=TUBE, zones=[Zone("adhesion", 0.0, 1.0, limb="A", y_start_cm=3.0,
                                                y_end_cm=5.0, facing=True)])
    line = centreline.u_tube(TUBE.limb_length_cm, TUBE.limb_spacing_cm, TUBE.bend_radius_cm)
    domain = Domain(None, None, None, line, "u-tube", cfg)
    for end in (3.0, 5.0):
        ulps = end + np.array([-4, -1, 0, 1, 4]) * np.spacing(end)
        assert np.all(domain.zone_of_s(ulps) == tags.ZONE_ID["adhesion"]), end
    outside = np.array([3.0 - 1e-6, 5.0 + 1e-6])
    assert np.all(domain.zone_of_s(outside) == tags.ZONE_ID["healthy"])


@pytest.mark.mpi
def test_facing_edge_puts_contact_points_where_the_rest_gap_is_smallest():
    """With ``facing_edge`` a line of vertices runs where the straight limbs face each other
    most closely, so the contact search at rest finds the exact smallest gap, S - 2 R_o, on
    every mesh (without it the nearest vertices sit off that line, by up to ~h_c^2 / (4 R_o))."""
    from parallel_gut.config import ContactConfig
    from parallel_gut.contact import SelfContact
    tube = TubeGeometry(mesh_size_cm=0.4, contact_mesh_size_cm=0.3, limb_spacing_cm=2.03,
                        facing_edge=True)
    domain = build(GeometryConfig(tube=tube), MPI.COMM_WORLD, use_cache=False)
    V = compat.function_space(domain.mesh, "Lagrange", 1, shape=(3,))
    walls = SelfContact(domain.mesh, domain.facet_tags, (tags.CONTACT_1, tags.CONTACT_2), V,
                        ContactConfig(search_radius_cm=0.5), 15.0)
    comm = domain.comm
    exact = tube.limb_spacing_cm - 2 * tube.outer_radius_cm
    pairing = walls.rest_pairing()
    assert len(pairing.surfaces) == 2   # the search ran (it skips surfaces out of reach)
    for pairs in pairing.surfaces:
        x, gaps = pairs.paired()
        gaps = gaps[(x[:, 1] > 0.5) & (x[:, 1] < tube.limb_length_cm - 0.5)]  # straight limbs
        # the vertices on the facing line: the gap is exact there, to 1e-5 cm (the gap is
        # measured along the partner facet's normal; the facets tilt by ~h_c / (2 R_o)),
        # against the 0.01 cm between rest and d_tol; and nowhere smaller
        on_line = np.abs(gaps - exact) < 1e-5
        assert comm.allreduce(float(np.min(gaps, initial=np.inf)), op=MPI.MIN) > exact - 1e-5
        assert comm.allreduce(int(on_line.sum())) >= (tube.limb_length_cm - 1.0) / 0.3


def test_meshing_the_same_geometry_twice_gives_the_same_mesh():
    """The mesh cache (and every warm-up keyed by it) assumes that a geometry and a gmsh
    version give one mesh: two builds on one machine must agree to the last bit in every
    cell's vertices and zone tag, and in the number of facets of each facet tag. (Across machines gmsh can differ by a few cells: docs/accuracy.md,
    'Mesh noise'; a stored mesh is what makes two machines agree.)"""
    cfg = GeometryConfig(tube=TUBE, zones=ZONES[:1])
    meshes = [build(cfg, MPI.COMM_SELF, use_cache=False) for _ in range(2)]

    def fingerprint(domain):
        mesh = domain.mesh
        cells = compat.as_array2d(mesh.geometry.dofmap)
        corners = mesh.geometry.x[cells].reshape(len(cells), -1)
        # the cells in the order of their corners' coordinates: a renumbering is no change
        order = np.lexsort(corners.T[::-1])
        zone = np.full(len(cells), -1)
        zone[domain.cell_tags.indices] = domain.cell_tags.values
        return corners[order], zone[order], np.sort(domain.facet_tags.values)

    first, second = (fingerprint(m) for m in meshes)
    assert first[0].shape == second[0].shape
    for a, b in zip(first, second):
        np.testing.assert_array_equal(a, b)
