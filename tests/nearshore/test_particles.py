"""Particle storage: add (ids never reused, fields set, capacity doubling), remove (order of
the rest kept), reorder (all rows, or the owned rows with the ghosts in place), reserve
(contents kept), and the refusals -- checked field by field against a copy kept by the test."""
import numpy as np
import pytest

from nearshore.particles import FLUID, INFLOW, WALL, Particles


def _filled(n=6, dim=2):
    P = Particles(dim, capacity=4)
    pos = np.arange(n * dim, dtype=float).reshape(n, dim)
    P.add(pos, velocity=np.ones((n, dim)) * np.arange(n)[:, None], kind=FLUID, mass=2.0,
          pressure=np.arange(n) * 10.0)
    return P, pos


def test_add_sets_every_field_and_hands_out_consecutive_ids():
    P, pos = _filled(6)
    assert P.n == 6 and P.next_id == 6
    np.testing.assert_array_equal(P.view("position"), pos)
    np.testing.assert_array_equal(P.view("id"), np.arange(6))
    np.testing.assert_array_equal(P.view("pressure"), np.arange(6) * 10.0)
    assert np.all(P.view("mass") == 2.0) and np.all(P.view("density") == P.rho0)
    assert np.all(P.view("face") == -1) and not P.view("normal").any()
    s = P.add([[100.0, 0.0], [101.0, 0.0]], kind=np.array([WALL, INFLOW]), mass=2.0, face=3,
              normal=[0.0, 1.0], density=990.0)
    assert s == slice(6, 8)
    np.testing.assert_array_equal(P.view("kind")[6:], [WALL, INFLOW])
    np.testing.assert_array_equal(P.view("id")[6:], [6, 7])
    np.testing.assert_array_equal(P.view("normal")[6:], [[0.0, 1.0], [0.0, 1.0]])
    assert np.all(P.view("face")[6:] == 3) and np.all(P.view("density")[6:] == 990.0)
    assert P.count(FLUID) == 6 and P.count(WALL) == 1 and P.count(INFLOW) == 1


def test_capacity_doubles_and_keeps_the_contents():
    P = Particles(3, capacity=4)
    caps = []
    for k in range(9):
        P.add([[k, 0.0, 0.0]], mass=1.0)
        caps.append(P.capacity)
    assert caps == [4, 4, 4, 4, 8, 8, 8, 8, 16]
    np.testing.assert_array_equal(P.view("position")[:, 0], np.arange(9))
    P.reserve(100)
    assert P.capacity == 100 and P.n == 9
    np.testing.assert_array_equal(P.view("position")[:, 0], np.arange(9))
    P.reserve(50)                                   # never shrinks
    assert P.capacity == 100
    # position, velocity, normal (3 x f8); pressure, density, mass, load_pressure; kind, id, face
    assert P.nbytes_per_particle() == pytest.approx(8 * 3 * 3 + 8 * 4 + 1 + 8 + 4)


def test_remove_keeps_the_order_of_the_rest_and_never_reuses_an_id():
    P, pos = _filled(6)
    mask = np.array([False, True, False, True, True, False])
    assert P.remove(mask) == 3
    assert P.n == 3
    np.testing.assert_array_equal(P.view("id"), [0, 2, 5])
    np.testing.assert_array_equal(P.view("position"), pos[[0, 2, 5]])
    np.testing.assert_array_equal(P.view("pressure"), [0.0, 20.0, 50.0])
    P.add([[9.0, 9.0]], mass=2.0)
    assert P.view("id")[-1] == 6                    # ids count on; 1, 3, 4 are gone for good


def test_reorder_permutes_every_field_and_can_leave_the_ghosts_in_place():
    P, pos = _filled(6)
    perm = np.array([5, 3, 1, 0, 2, 4])
    before = {name: P.view(name).copy() for name in P.FIELDS}
    P.reorder(perm)
    for name in P.FIELDS:
        np.testing.assert_array_equal(P.view(name), before[name][perm], err_msg=name)
    # owned rows only: the ghosts [n_owned, n) keep their rows
    P, pos = _filled(6)
    P.n_owned = 4
    P.reorder(np.array([3, 2, 1, 0]))
    np.testing.assert_array_equal(P.view("id"), [3, 2, 1, 0, 4, 5])
    with pytest.raises(ValueError, match="perm"):
        P.reorder(np.arange(5))


def test_state_round_trip_is_exact():
    P, _ = _filled(5, dim=3)
    P.faces = [{"name": "B1.west"}]
    Q = Particles.from_state(P.state())
    for name in P.FIELDS:
        np.testing.assert_array_equal(Q.view(name), P.view(name), err_msg=name)
    assert Q.next_id == P.next_id and Q.faces == P.faces and Q.dim == 3


def test_bad_input_is_refused_naming_what_is_wrong():
    P = Particles(2)
    with pytest.raises(ValueError, match="shape"):
        P.add(np.zeros((3, 3)), mass=1.0)
    with pytest.raises(ValueError, match="non-finite"):
        P.add([[np.nan, 0.0]], mass=1.0)
    with pytest.raises(ValueError, match="kind"):
        P.add([[0.0, 0.0]], kind=7, mass=1.0)
    with pytest.raises(ValueError, match="kind"):
        P.add([[0.0, 0.0], [1.0, 0.0]], kind=np.array([0, 5]), mass=1.0)
    with pytest.raises(ValueError, match="mass"):
        P.add([[0.0, 0.0]])
    with pytest.raises(ValueError, match="mask"):
        P.remove(np.zeros(3, bool))
    with pytest.raises(ValueError, match="dim"):
        Particles(4)
    with pytest.raises(ValueError, match="capacity"):
        Particles(2, capacity=0)
    with pytest.raises(ValueError, match="n_owned"):
        P.n_owned = 5
    with pytest.raises(ValueError, match="not a particle field"):
        P.view("temperature")
    assert P.n == 0 and P.next_id == 0               # nothing half-added


def test_drop_ghosts_forgets_the_ghost_rows_and_leaves_the_owned_range_open():
    """A callback that adds particles on a rank drops the ghosts first: the owned rows stay,
    n falls to them, and n_owned is unset again so that what it adds is owned."""
    P = Particles(2, capacity=8)
    P.add(np.zeros((5, 2)), mass=1.0)
    P.n_owned = 3                       # rows 3, 4 are ghosts
    assert P.drop_ghosts() == 2
    assert P.n == 3 and P.n_owned == 3 and P._n_owned is None
    P.add(np.ones((2, 2)), mass=1.0)
    assert P.n_owned == 5               # the new rows are owned
    assert P.drop_ghosts() == 0         # one rank, no ghosts: nothing to drop
