"""Structural model (scikit-fem): beam/plate theory, equilibrium, hydrostatic wall, geometry, outputs."""
import numpy as np
import pytest

from cases.checks import fem as checks_fem
from coupling.structure import solve_static
from coupling.structure_mesh import box_mesh, building_mesh
from coupling.structure_output import plot_deformed, write_vtu

B1 = dict(min=[0.0, 0.0, 0.0], max=[0.4, 0.4, 0.3], wall=0.02)
OPEN = [{"face": "west", "min": [0.0, 0.15, 0.05], "max": [0.0, 0.25, 0.2]}]
INNER = [{"min": [0.19, 0.02, 0.0], "max": [0.21, 0.38, 0.28]}]


def test_cantilever_wall_strip_uniform_pressure_matches_beam_theory_at_default_mesh():
    row = checks_fem.check_cantilever_uniform()
    assert row["passed"], row
    assert abs(row["error"]) < 0.02


def test_cantilever_wall_strip_hydrostatic_pressure_matches_q0_L4_over_30EI():
    row = checks_fem.check_cantilever_hydrostatic()
    assert abs(row["error"]) < 0.02, row


def test_clamped_thin_plate_matches_kirchhoff_plate_theory():
    row = checks_fem.check_clamped_plate()
    assert abs(row["error"]) < 0.02, row


def test_sum_of_base_reactions_balances_applied_load_on_building_with_opening():
    row = checks_fem.check_equilibrium(size=0.1)
    assert row["error"] < 1e-8, row
    assert row["applied_N"] > 0


def test_wall_holding_still_water_has_base_reaction_half_rho_g_b_h2():
    row = checks_fem.check_hydrostatic_wall_reaction()
    assert abs(row["error"]) < 1e-8, row


def test_first_order_hexahedra_lock_in_bending_and_second_order_converge(tmp_path):
    rows = checks_fem.fem_study(orders=(1, 2), sizes=(1 / 4, 1 / 8))
    assert checks_fem.plot_fem_study(rows, tmp_path / "study.png").endswith("study.png")
    err = {(r["order"], r["size"]): abs(r["error"]) for r in rows}
    assert err[(1, 1 / 8)] > 10 * err[(2, 1 / 8)]       # locking: Hex1 is far too stiff
    assert err[(1, 1 / 8)] > 0.3
    assert err[(2, 1 / 8)] < err[(2, 1 / 4)] / 2        # Hex2 converges under refinement
    # the degrees of freedom are 3 per node of the structured strip 0.05 x 0.1 x 1.0 m:
    # elements (through x, through y, ceil(L/size)), Hex1 2 through (locking needs 2), Hex2 1;
    # nodes (order n_e + 1) per axis, Hex2 being the 27-node brick
    for r in rows:
        k = r["order"]
        ne = (2, 2) if k == 1 else (1, 1)
        nz = round(1.0 / r["size"])
        nodes = (k * ne[0] + 1) * (k * ne[1] + 1) * (k * nz + 1)
        assert r["dofs"] == 3 * nodes, r


def test_building_mesh_volume_is_walls_plus_roof_minus_opening_plus_inner_wall():
    from skfem import Basis, ElementHex1
    m = building_mesh(**B1, openings=OPEN, inner_walls=INNER, size=0.1)
    vol = Basis(m, ElementHex1()).dx.sum()
    walls = (0.4 * 0.4 - 0.36 * 0.36) * 0.28
    roof = 0.4 * 0.4 * 0.02
    hole = 0.10 * 0.15 * 0.02
    inner = 0.02 * 0.36 * 0.28
    assert vol == pytest.approx(walls + roof - hole + inner, rel=1e-12)
    assert m.p.shape[1] == len(np.unique(m.t))             # no orphan nodes
    for name in ("base", "roof", "west", "east", "south", "north", "west_inner"):
        assert len(m.boundaries[name]) > 0


def test_building_mesh_refuses_unresolved_walls_and_openings_off_the_face():
    with pytest.raises(ValueError, match="size"):
        building_mesh(**B1, size=0.5)
    with pytest.raises(ValueError, match="through"):
        building_mesh(**B1, order=1, through=1)
    with pytest.raises(ValueError, match="wall"):
        building_mesh([0, 0, 0], [0.4, 0.4, 0.3], wall=0.25)
    with pytest.raises(ValueError, match=r"openings\[0\]"):
        building_mesh(**B1, openings=[{"face": "west", "min": [0, 0.3, 0.05], "max": [0, 0.5, 0.2]}])
    with pytest.raises(ValueError, match="face"):
        building_mesh(**B1, openings=[{"face": "up", "min": [0, 0.1, 0.05], "max": [0, 0.2, 0.2]}])


def test_solve_static_refuses_impossible_material():
    m = box_mesh([0, 0, 0], [0.05, 0.1, 1.0], size=0.5)
    p = lambda x, y, z: 0 * x
    for E, nu, key in [(1e9, 0.5, "nu"), (1e9, -1.0, "nu"), (0.0, 0.2, "E"), (-1.0, 0.2, "E")]:
        with pytest.raises(ValueError, match=key):
            solve_static(m, E, nu, "west", p)


def test_building_result_writes_paraview_vtu_and_png(tmp_path):
    import meshio
    m = building_mesh(**B1, openings=OPEN, size=0.1)
    res = solve_static(m, 3.0e10, 0.2, "west", lambda x, y, z: 1.0e3 * np.maximum(0.2 - z, 0))
    # the load by hand: 1000 (0.2 - z) Pa over the 0.4 m x 0.2 m of the west face below
    # z = 0.2, less the opening (y 0.15..0.25, z 0.05..0.2): 1000 (0.4 0.2^2/2 - 0.1 0.15^2/2)
    applied = 1.0e3 * (0.4 * 0.2 ** 2 / 2 - 0.1 * 0.15 ** 2 / 2)      # 6.875 N towards +x
    assert res.applied[0] == pytest.approx(applied, rel=1e-10)
    # pushed on the west face towards +x: the building moves +x, the base holds it back with
    # exactly the applied force (equilibrium)
    assert res.reactions[0] == pytest.approx(-applied, rel=1e-8)
    assert res.displacement[0].mean() > 0 and res.displacement_max > 0
    vtu = write_vtu(tmp_path / "structure.vtu", res)
    back = meshio.read(vtu)
    assert back.point_data["displacement"].shape == (m.p.shape[1], 3)
    np.testing.assert_allclose(back.point_data["displacement"], res.displacement.T, rtol=1e-12)
    assert np.allclose(back.point_data["von_mises"], res.von_mises)
    hexes = back.cells_dict["hexahedron"]
    # VTK ordering: vertex 0 is the low corner and vertex 6 the high corner of each cell
    assert np.all(back.points[hexes[:, 6]] - back.points[hexes[:, 0]] > 0)
    png = plot_deformed(tmp_path / "structure.png", res)
    with open(png, "rb") as f:
        assert f.read(8) == b"\x89PNG\r\n\x1a\n"
    assert not list(tmp_path.glob("*.part"))


def test_floating_inner_wall_is_refused_because_it_would_make_the_stiffness_singular():
    with pytest.raises(ValueError, match="inner_walls"):
        building_mesh(**B1, size=0.1, inner_walls=[{"min": [0.15, 0.15, 0.05], "max": [0.25, 0.25, 0.1]}])


def test_face_loads_integrate_hydrostatic_pressure_on_every_named_face():
    from coupling.structure import face_loads
    m = building_mesh(**B1, inner_walls=INNER, size=0.1)
    rho_g, h = 9810.0, 0.28     # a grid line: the kink of (h - z)+ is integrated exactly
    out = face_loads(m, lambda x, y, z: rho_g * np.maximum(h - z, 0.0))
    # outer west face: 0.4 wide, no opening; inner0_west: the inner wall's face, 0.36 wide
    assert out["west"]["force"] == pytest.approx(0.5 * rho_g * 0.4 * h ** 2, rel=1e-10)
    assert out["inner0_west"]["force"] == pytest.approx(0.5 * rho_g * 0.36 * h ** 2, rel=1e-10)
    assert out["west"]["area"] == pytest.approx(0.4 * 0.3, rel=1e-12)
    assert out["roof"]["force"] == 0.0


def test_wall_loaded_from_still_water_particles_matches_exact_hydrostatic_response():
    row = checks_fem.check_wall_from_particles()
    assert abs(row["error_force"]) < 0.02 and abs(row["error_deflection"]) < 0.02, row


def test_surface_von_mises_at_mid_height_matches_beam_bending_stress_in_plane_strain():
    # M = q (L - z)^2 / 2, surface sigma_zz = +-6 M / t^2, sigma_yy = nu sigma_zz (plane strain):
    # sigma_vm = |sigma_zz| sqrt(1 - nu + nu^2)
    q, L, t, nu = 1.0e3, checks_fem.L_REF, checks_fem.T_REF, checks_fem.NU_REF
    _, _, res = checks_fem.cantilever_strip("uniform", q=q)
    mid = np.abs(res.mesh.p[2] - 0.5 * L) < 1e-12
    sigma = 6 * q * (0.5 * L) ** 2 / 2 / t ** 2
    np.testing.assert_allclose(res.von_mises[mid], sigma * np.sqrt(1 - nu + nu ** 2), rtol=0.02)


@pytest.mark.slow
def test_full_structural_checks_pass_at_validate_settings():
    rows = checks_fem.run_all()
    assert all(r["passed"] for r in rows), [r for r in rows if not r["passed"]]
    study = checks_fem.fem_study()
    e2 = [abs(r["error"]) for r in study if r["order"] == 2]
    assert all(b < a for a, b in zip(e2, e2[1:]))
