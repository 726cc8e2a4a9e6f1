"""Checks of the 3D frame FE model against closed forms (Euler–Bernoulli beams)."""

import numpy as np
import pytest

from vbi_core.bridge.fe_builders import (
    continuous_girder,
    mode_table,
    paper_2014_bridge,
    rigid_frame,
    simple_spans_fe,
)
from vbi_core.bridge.fe_frame import (
    BeamSection,
    FrameModel,
    deck_displacement,
    modes_along_track,
    point_load_on_deck,
    solve_modes,
    static_deflection,
)
from vbi_core.bridge.modal import MODE_KINDS, ModalBridge

# a section whose first vertical, lateral and torsional modes are well apart
SEC = BeamSection(E_Pa=3.0e10, A_m2=5.0, J_m4=4.0, Iy_m4=3.0, Iz_m4=8.0, rho_kg_m3=2500.0, nu=0.2)
L_SS = 30.0


def ss_beam(L=L_SS, n_el=60, sec=SEC, extra=0.0, radius=0.0):
    m = FrameModel("ss beam")
    nodes = [m.add_node(x) for x in np.linspace(0.0, L, n_el + 1)]
    for a, b in zip(nodes[:-1], nodes[1:]):
        m.add_element(a, b, sec, extra_mass_kg_m=extra, extra_radius_m=radius, deck=True)
    m.add_support(nodes[0], "pinned")
    m.add_support(nodes[-1], "roller_x")
    return m, nodes


def closed_forms(L, sec, extra=0.0, radius=0.0):
    m = sec.rho_kg_m3 * sec.A_m2 + extra
    ip = sec.rho_kg_m3 * (sec.Iy_m4 + sec.Iz_m4) + extra * radius**2
    G = sec.E_Pa / (2 * 1.2)
    return {
        "vertical": (np.pi / L) ** 2 * np.sqrt(sec.E_Pa * sec.Iy_m4 / m),
        "lateral": (np.pi / L) ** 2 * np.sqrt(sec.E_Pa * sec.Iz_m4 / m),
        "torsional": np.pi / L * np.sqrt(G * sec.J_m4 / ip),
    }, m, ip


def first_of(eig_or_bridge, kind):
    kinds = list(eig_or_bridge.kinds)
    assert kind in kinds, kinds
    return kinds.index(kind)


@pytest.mark.parametrize("extra,radius", [(0.0, 0.0), (4000.0, 2.0)])
def test_simply_supported_frequencies(extra, radius):
    m, _ = ss_beam(extra=extra, radius=radius)
    eig = solve_modes(m, n_modes=10)
    ref, _, _ = closed_forms(L_SS, SEC, extra, radius)
    for kind, w in ref.items():
        got = eig.omega_rad_s[first_of(eig, kind)]
        assert got == pytest.approx(w, rel=5e-3), kind


def test_oblique_cantilever_local_axes():
    """A cantilever along an oblique 3D direction keeps the closed-form
    frequencies of its own local planes (local-axis transformation):
    1.875² √(EI/(m L⁴)) with Iy and Iz, torsion (π/2L)√(GJ/I_p)."""
    L, n_el = 25.0, 40
    d = np.array([np.cos(0.6), np.sin(0.6), 0.4])
    d /= np.linalg.norm(d)
    m = FrameModel("oblique")
    nodes = [m.add_node(*(s * d)) for s in np.linspace(0.0, L, n_el + 1)]
    for a, b in zip(nodes[:-1], nodes[1:]):
        m.add_element(a, b, SEC)
    m.add_support(nodes[0], "fixed")
    w = solve_modes(m, n_modes=8).omega_rad_s
    mass, ip = SEC.mass_kg_m, SEC.polar_mass_kg_m
    for ref in (
        1.875104**2 * np.sqrt(SEC.E_Pa * SEC.Iy_m4 / (mass * L**4)),
        1.875104**2 * np.sqrt(SEC.E_Pa * SEC.Iz_m4 / (mass * L**4)),
        np.pi / (2 * L) * np.sqrt(SEC.shear_modulus_Pa * SEC.J_m4 / ip),
    ):
        assert np.min(np.abs(w / ref - 1.0)) < 5e-3, (ref, w)
    # a static tip load along the local z axis deflects along local z only
    R = m.elements[0].R
    u = static_deflection(m, {nodes[-1]: np.r_[1e6 * R[2], 0, 0, 0]})
    tip = u[nodes[-1], :3]
    assert tip @ R[2] == pytest.approx(1e6 * L**3 / (3 * SEC.E_Pa * SEC.Iy_m4), rel=1e-6)
    assert abs(tip @ R[1]) < 1e-9 * abs(tip @ R[2])


def test_cantilever_pier_both_planes():
    """A vertical member fixed at its base: local y = global Y, so Iy governs
    sway along x and Iz sway along y."""
    H, n_el = 60.0, 30
    sec = BeamSection(E_Pa=3.4e10, A_m2=20.0, J_m4=300.0, Iy_m4=150.0, Iz_m4=90.0, rho_kg_m3=2500.0)
    m = FrameModel("pier")
    nodes = [m.add_node(0.0, 0.0, z) for z in np.linspace(0.0, H, n_el + 1)]
    for a, b in zip(nodes[:-1], nodes[1:]):
        m.add_element(a, b, sec)
    m.add_support(nodes[0], "fixed")
    eig = solve_modes(m, n_modes=4)
    mass = sec.rho_kg_m3 * sec.A_m2
    wx = 1.875104**2 * np.sqrt(sec.E_Pa * sec.Iy_m4 / (mass * H**4))
    wy = 1.875104**2 * np.sqrt(sec.E_Pa * sec.Iz_m4 / (mass * H**4))
    assert eig.omega_rad_s[first_of(eig, "longitudinal")] == pytest.approx(wx, rel=5e-3)
    assert eig.omega_rad_s[first_of(eig, "lateral")] == pytest.approx(wy, rel=5e-3)
    # and the cantilever tip under a lateral load: F H^3 / (3 E Iz)
    u = static_deflection(m, {nodes[-1]: (0, 1e6, 0, 0, 0, 0)})
    assert u[nodes[-1], 1] == pytest.approx(1e6 * H**3 / (3 * sec.E_Pa * sec.Iz_m4), rel=1e-6)


def test_mass_normalisation_and_orthogonality():
    b = rigid_frame([40.0, 60.0, 40.0], [30.0, 35.0], SEC,
                    BeamSection(E_Pa=3e10, A_m2=12.0, J_m4=40.0, Iy_m4=25.0, Iz_m4=20.0, rho_kg_m3=2500.0),
                    extra_mass_kg_m=3000.0, extra_radius_m=1.5, pier_top_offset_m=2.0, n_modes=15,
                    element_length_m=2.0)
    model, eig = b.metadata["fe_model"], b.metadata["fe_modes"]
    K, M = model.assemble()
    phi = eig.shapes
    np.testing.assert_allclose(phi.T @ (M @ phi), np.eye(eig.n_modes), atol=1e-9)
    kk = phi.T @ (K @ phi)
    np.testing.assert_allclose(kk, np.diag(eig.omega_rad_s**2), atol=1e-7 * eig.omega_rad_s[-1] ** 2)
    assert np.all(np.diff(eig.omega_rad_s) >= 0)
    assert set(b.kinds) <= set(MODE_KINDS)
    np.testing.assert_allclose(eig.energy_shares.sum(axis=1), 1.0)


@pytest.fixture(scope="module")
def paper():
    return paper_2014_bridge(n_modes=20)


def test_paper_bridge_frequencies(paper):
    w_lat = paper.omega_rad_s[first_of(paper, "lateral")]
    w_ver = paper.omega_rad_s[first_of(paper, "vertical")]
    assert w_lat == pytest.approx(2.14, rel=0.05)
    assert w_ver == pytest.approx(5.94, rel=0.05)


def test_paper_bridge_modal_bridge(paper):
    assert isinstance(paper, ModalBridge)
    assert paper.x_m[0] == 0.0 and paper.x_m[-1] == pytest.approx(344.0)
    assert np.max(np.diff(paper.x_m)) <= 0.5 + 1e-12
    assert paper.span_ends_m == pytest.approx((0.0, 88.0, 256.0, 344.0))
    assert [s.name for s in paper.stations] == ["span1-mid", "span2-mid", "span3-mid"]
    assert paper.stations[1].x_m == pytest.approx(172.0)
    assert paper.track_eccentricity_m == 0.0 and 2.0 <= paper.rail_height_m <= 3.0
    assert paper.damping_ratio[:2] == pytest.approx([0.05, 0.05])
    assert np.all(paper.damping_ratio[2:] > 0.05)  # Rayleigh grows above the fit points
    el = max(e.length_m for e in paper.metadata["fe_model"].elements if e.deck)
    assert el <= 4.0
    # deck vanishes at the abutments (rollers fix uy, uz, rx)
    for arr in (paper.vertical, paper.lateral, paper.torsion):
        assert np.allclose(arr[[0, -1]], 0.0)
    table = mode_table(paper).splitlines()
    assert len(table) == 2 + paper.n_modes
    assert table[2].split()[:2] == ["1", f"{paper.omega_rad_s[0]:.4f}"] and "lateral" in table[2]


def test_decoupled_components_of_the_paper_frame_are_exact_zeros_and_only_round_off_is_dropped(paper):
    # the frame is symmetric about its vertical plane: an in-plane mode has no deck lateral motion or roll and an
    # out-of-plane one no vertical motion, except for the eigen-solver's round-off, which modes_along_track drops
    # (set to exactly zero) so that the solver's products may skip those modes; the raw shapes are the reference
    from vbi_core.bridge.fe_frame import DECOUPLED_TOL

    model, eig = paper.metadata["fe_model"], paper.metadata["fe_modes"]
    raw = deck_displacement(model, eig.shapes, paper.x_m, model.deck_line()[0])  # (n_x, 3, N), not cleaned
    kept = np.stack([paper.vertical, paper.lateral, paper.torsion], axis=1)
    scale = np.abs(raw).max(axis=(0, 2))  # each component's largest over all modes
    dropped = np.all(kept == 0.0, axis=0)  # (3, N)
    assert dropped.sum() >= paper.n_modes - 2  # nearly every mode is in-plane or out-of-plane
    assert not dropped.all(axis=0).any()  # no mode lost all its deck motion
    for c in range(3):
        assert np.abs(raw[:, c, dropped[c]]).max() <= DECOUPLED_TOL * scale[c]
        np.testing.assert_array_equal(kept[:, c, ~dropped[c]], raw[:, c, ~dropped[c]])
        # a clear gap: what is kept is far above round-off
        assert np.abs(raw[:, c, ~dropped[c]]).max(axis=0).min() > 1e3 * DECOUPLED_TOL * scale[c]
    vertical = [k == "vertical" for k in paper.kinds]
    assert np.all(dropped[1:, vertical]) and not np.any(dropped[0, vertical])


def test_modes_along_track_match_sine():
    m, _ = ss_beam()
    b = modes_along_track(m, solve_modes(m, n_modes=10))
    assert np.max(np.diff(b.x_m)) <= 0.5 + 1e-12
    _, mass, ip = closed_forms(L_SS, SEC)
    s = np.sin(np.pi * b.x_m / L_SS)
    for kind, arr, mm in (("vertical", b.vertical, mass), ("lateral", b.lateral, mass), ("torsional", b.torsion, ip)):
        k = first_of(b, kind)
        ref = np.sqrt(2.0 / (mm * L_SS)) * s
        got = arr[:, k] * np.sign(arr[len(b.x_m) // 2, k])
        assert np.max(np.abs(got - ref)) <= 0.01 * ref.max(), kind
        others = [a for a in (b.vertical, b.lateral, b.torsion) if a is not arr]
        assert all(np.max(np.abs(o[:, k])) < 1e-8 * ref.max() for o in others)
    assert [st.name for st in b.stations] == ["span1-mid"] and b.stations[0].x_m == pytest.approx(15.0)


def test_static_midspan_point_load():
    m, nodes = ss_beam()
    F, Fy, T = -2.0e5, 1.0e5, 3.0e5
    u = static_deflection(m, point_load_on_deck(m, L_SS / 2, F, Fy, T))
    mid = nodes[len(nodes) // 2]
    E, G = SEC.E_Pa, SEC.shear_modulus_Pa
    assert u[mid, 2] == pytest.approx(F * L_SS**3 / (48 * E * SEC.Iy_m4), rel=5e-3)
    assert u[mid, 1] == pytest.approx(Fy * L_SS**3 / (48 * E * SEC.Iz_m4), rel=5e-3)
    assert u[mid, 3] == pytest.approx(T * L_SS / (4 * G * SEC.J_m4), rel=5e-3)


def test_static_off_node_load_is_consistent():
    """Coarse mesh, load inside an element: nodal deflections of Hermite
    elements are exact, and the interpolation at the load point is close."""
    m, nodes = ss_beam(n_el=6)  # 5 m elements, a node at mid-span
    F, b = -1.0e5, 8.3  # load 8.3 m from the right end (inside an element)
    a = L_SS - b
    u = static_deflection(m, point_load_on_deck(m, a, F))
    EI = SEC.E_Pa * SEC.Iy_m4
    mid = nodes[3]
    assert u[mid, 2] == pytest.approx(F * b * (3 * L_SS**2 - 4 * b**2) / (48 * EI), rel=1e-9)
    at_load = deck_displacement(m, u, [a])[0, 0]
    assert at_load == pytest.approx(F * a**2 * b**2 / (3 * EI * L_SS), rel=5e-3)


def test_rigid_link_offset_cantilever():
    """A cantilever of height H with a rigid arm d on top, lateral load F at the
    arm's end: u = F(H^3/3 + d H^2 + d^2 H)/EI."""
    H, d, F = 20.0, 3.0, 1.0e6
    m = FrameModel("link")
    nodes = [m.add_node(0.0, 0.0, z) for z in np.linspace(0.0, H, 11)]
    for p, q in zip(nodes[:-1], nodes[1:]):
        m.add_element(p, q, SEC)
    m.add_support(nodes[0], "fixed")
    s = m.add_node(0.0, 0.0, H + d)
    m.add_rigid_link(nodes[-1], s)
    u = static_deflection(m, {s: (0, F, 0, 0, 0, 0)})
    EI = SEC.E_Pa * SEC.Iz_m4
    assert u[s, 1] == pytest.approx(F * (H**3 / 3 + d * H**2 + d**2 * H) / EI, rel=1e-9)
    assert u[s, 3] == pytest.approx(u[nodes[-1], 3])  # same rotation


def test_simple_spans_and_continuous_builders():
    mass = SEC.mass_kg_m
    EI = SEC.E_Pa * SEC.Iy_m4
    b = simple_spans_fe([20.0, 30.0], SEC, n_modes=12)
    wv = [b.omega_rad_s[k] for k, kind in enumerate(b.kinds) if kind == "vertical"]
    assert wv[0] == pytest.approx((np.pi / 30.0) ** 2 * np.sqrt(EI / mass), rel=5e-3)
    assert wv[1] == pytest.approx((np.pi / 20.0) ** 2 * np.sqrt(EI / mass), rel=5e-3)
    assert [s.x_m for s in b.stations] == pytest.approx([10.0, 35.0])
    # two equal continuous spans: (π/L)² and (3.9266/L)² √(EI/m)
    c = continuous_girder([25.0, 25.0], SEC, n_modes=12, element_length_m=1.0)
    wv = [c.omega_rad_s[k] for k, kind in enumerate(c.kinds) if kind == "vertical"]
    assert wv[0] == pytest.approx((np.pi / 25.0) ** 2 * np.sqrt(EI / mass), rel=5e-3)
    assert wv[1] == pytest.approx((3.9266 / 25.0) ** 2 * np.sqrt(EI / mass), rel=5e-3)
    assert c.span_ends_m == pytest.approx((0.0, 25.0, 50.0))


def test_cutoff_and_sparse_path():
    m, _ = ss_beam(n_el=40)
    dense = solve_modes(m, n_modes=8)
    sparse = solve_modes(m, n_modes=8, sparse_above=0)
    np.testing.assert_allclose(sparse.omega_rad_s, dense.omega_rad_s, rtol=1e-8)
    cut = solve_modes(m, cutoff_rad_s=100.0)
    assert np.all(cut.omega_rad_s <= 100.0)
    assert cut.n_modes == int(np.sum(dense.omega_rad_s <= 100.0))
