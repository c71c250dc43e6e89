"""Load balancing: the measured-time balancer equalises an uneven static cost field."""
import numpy as np
import pytest

from nearshore.balance import CountBalancer, TimeBalancer, imbalance
from cases.checks.balance import validate_static_balance
from nearshore.balance_sim import (VALIDATE_COST, moving_front_study, piece_times, run_balancer, seed_case,
                                   uneven_static_scene)
from nearshore.mpi import SerialComm
from nearshore.slicegrid import SliceGrid

COST = VALIDATE_COST


def _uneven_scene(n=24000):
    return uneven_static_scene(n)


def test_imbalance_is_max_over_mean_minus_one():
    assert imbalance([1.0, 1.0, 1.0]) == 0.0
    assert imbalance([2.0, 1.0, 1.0, 0.0]) == pytest.approx(2.0 / 1.0 - 1.0)
    with pytest.raises(ValueError, match="times"):
        imbalance([])


@pytest.mark.parametrize("nx, ny", [(2, 2), (4, 1)])
def test_time_balancer_equalises_an_uneven_static_cost_field(nx, ny):
    scene = _uneven_scene()
    n_i = scene.counts.sum(axis=1)
    grid = SliceGrid.initial(nx, ny, scene.positions, 0.5, weights=n_i)
    start = piece_times(grid, scene, COST)["imbalance"]
    t = run_balancer(grid.copy(), scene, COST, "time", rounds=20)
    c = run_balancer(grid.copy(), scene, COST, "count", rounds=20)
    print(f"{nx}x{ny}: start {start:.3f}, time balancer {t['imbalance'][-1]:.4f}, "
          f"count balancer {c['imbalance'][-1]:.3f}")
    assert start > 0.3                      # equal counts are far from equal times here
    assert t["imbalance"][-1] < 0.05        # the figure: < 5 % within 20 rounds
    assert c["imbalance"][-1] > 0.3         # equal counts stay unequal in time
    assert t["time_per_step"][-1] < c["time_per_step"][-1]
    # the time balancer kept the guard: pieces at least the halo wide and in order
    g = SliceGrid.from_state(t["state"]["grid"])
    assert np.all(np.diff(g.x_bounds) >= g.halo - 1e-9)


def test_guard_holds_when_one_rank_is_very_slow():
    grid = SliceGrid.from_domain(4, 2, [0, 0, 0], [8.0, 4.0, 1.0], halo=0.6)
    b = TimeBalancer(grid, damping=1.0)
    for _ in range(30):
        b.update([100.0, 1, 1, 1, 1, 1, 1, 1e-9])
        assert np.all(np.diff(grid.x_bounds) >= 0.6 - 1e-9)
        assert np.all(np.diff(grid.y_bounds, axis=1) >= 0.6 - 1e-9)
        assert grid.x_bounds[0] == 0.0 and grid.x_bounds[-1] == 8.0


def test_restarted_balancer_continues_exactly():
    scene = _uneven_scene(6000)
    g = SliceGrid.initial(2, 2, scene.positions, 0.5)
    a = TimeBalancer(g.copy())
    for _ in range(4):
        a.update(piece_times(a.grid, scene, COST)["total"])
    saved = a.state()
    b = TimeBalancer(SliceGrid.from_state(saved["grid"]))
    b.load_state(saved)
    for _ in range(4):
        a.update(piece_times(a.grid, scene, COST)["total"])
        b.update(piece_times(b.grid, scene, COST)["total"])
    assert np.array_equal(a.grid.x_bounds, b.grid.x_bounds)
    assert np.array_equal(a.grid.y_bounds, b.grid.y_bounds)
    assert a.history == b.history
    with pytest.raises(ValueError, match="balancer"):
        CountBalancer(g.copy()).load_state(saved)


def test_rebalance_gathers_on_one_rank_and_bad_parameters_are_refused():
    g = SliceGrid.from_domain(1, 1, [0, 0, 0], [4.0, 4.0, 1.0], halo=0.5)
    b = TimeBalancer(g, balance_every=10)
    assert b.rebalance(SerialComm(), 0.2) is g and b.history == [0.0]
    assert b.due(20) and not b.due(5) and not b.due(0)
    with pytest.raises(ValueError, match="damping"):
        TimeBalancer(g, damping=0.0)
    with pytest.raises(ValueError, match="min_width"):
        TimeBalancer(g, min_width=0.1)
    with pytest.raises(ValueError, match="values"):
        b.update([1.0, 2.0])


def test_seed_case_time_balancing_beats_count_balancing():
    r = seed_case(ranks=100, rounds=20, verbose=False)
    assert r["layout"] == [10, 10]
    assert r["particles"] == pytest.approx(52.2e6, rel=1e-3)   # 28.5 M water + 23.7 M wall
    assert r["time_balancer"]["imbalance"] < 0.05
    assert r["time_balancer"]["time_per_step"] < r["count_balancer"]["time_per_step"]


def test_time_balancer_follows_a_moving_dam_break_front():
    r = moving_front_study(4, 1, rounds=40, verbose=False)
    print(f"moving front 4x1: time balancer max {r['time']['max_after_warmup']:.3f}, "
          f"count balancer max {r['count']['max_after_warmup']:.3f}")
    assert r["time"]["max_after_warmup"] < 0.15     # the figure for a moving front
    assert r["time"]["mean"] < r["count"]["mean"]


def test_validate_static_balance_reports_pass():
    r = validate_static_balance(layouts=((2, 2),))
    assert r["passed"] and r["error"] < 0.05 and r["layouts"]["2x2"]["rounds_to_5_percent"] <= 20


def test_step_clock_adds_compute_and_communication_time():
    from nearshore.balance import StepClock
    import time as _t
    c = StepClock()
    for _ in range(2):
        with c.compute():
            _t.sleep(0.01)
        with c.comm():
            _t.sleep(0.005)
        c.end_step()
    assert c.steps == 2 and c.compute_s >= 0.02 and c.comm_s >= 0.01
    assert c.per_step() == pytest.approx((c.compute_s + c.comm_s) / 2)


def test_step_cost_fit_recovers_the_cost_ratio_of_a_drifting_machine():
    """fit_step_costs fits each round's split only: a machine whose speed drifts by 2x between
    rounds (a shared machine) and 3 % noise per rank still gives the per-particle cost ratio
    of wall to fluid (1 : 8) to 10 % and every rank's share of the round to 3 %."""
    from nearshore.balance_round import fit_step_costs
    rng = np.random.default_rng(3)
    c_true = np.array([8e-6, 1e-6, 0.5e-6])
    rounds, ranks = 8, 4
    f = rng.uniform([500, 200, 50], [5000, 3000, 800], size=(rounds, ranks, 3))
    speed = rng.uniform(0.5, 1.0, size=(rounds, 1))
    t = (f @ c_true) / speed * (1 + 0.03 * rng.standard_normal((rounds, ranks)))
    c = fit_step_costs(f, t)
    assert np.all(c >= 0)
    assert c[1] / c[0] == pytest.approx(c_true[1] / c_true[0], rel=0.1)
    # the ghost term (1 % of the work here) is not identifiable under 3 % noise, but the
    # split the balancer needs -- each rank's share of the round -- is right to ~1 %
    share = lambda T: T / T.sum(axis=1, keepdims=True)
    assert np.abs(share(f @ c) / share(f @ c_true) - 1).max() < 0.03
    assert (f @ c).sum() == pytest.approx(t.sum(), rel=1e-9)
    with pytest.raises(ValueError, match="features"):
        fit_step_costs(f[0], t[0])


def test_lead_extrapolates_the_balanced_bound_and_survives_a_restart():
    """lead = 1 moves the target one round ahead along the last change of the balanced
    estimate b*; measured on the real dam break it oscillates (see bench_scaling --front),
    so it is off by default. Its estimate is part of the state."""
    g = SliceGrid.from_domain(2, 1, [0, 0, 0], [4.0, 1.0, 1.0], halo=0.1)
    b = TimeBalancer(g, damping=1.0, lead=1.0)
    # balanced first (b* = 2), then the load moves west: the west piece is heavier
    b.update([1.0, 1.0])
    assert g.x_bounds[1] == pytest.approx(2.0)
    b.update([1.2, 0.8])       # linear model: F(2) = 0.6, so b* = 2 * 0.5 / 0.6 = 5/3
    assert g.x_bounds[1] == pytest.approx(5 / 3 + 1.0 * (5 / 3 - 2.0))
    saved = b.state()
    c = TimeBalancer(SliceGrid.from_state(saved["grid"]))
    c.load_state(saved)
    assert c.lead == 1.0 and np.allclose(c._star_x, b._star_x)
    with pytest.raises(ValueError, match="lead"):
        TimeBalancer(g, lead=-1.0)


@pytest.mark.parametrize("nx, ny", [(2, 1), (3, 2)])
def test_cost_map_bounds_give_every_piece_the_same_modelled_cost(nx, ny):
    """The model clock's round: with a cost per particle the cut F(b_k) = k/m is solved
    directly from the binned cost map; each piece then holds 1/m of the cost to within a
    bin's share, and the guard (pieces >= min_width, in order) holds."""
    from nearshore.balance import cost_map_bounds
    rng = np.random.default_rng(3)
    # a dam-break-like load: dense water at the west, cheap walls everywhere
    water = np.c_[rng.uniform(0.0, 1.0, 20000), rng.uniform(0.0, 1.0, 20000)]
    walls = np.c_[rng.uniform(0.0, 4.0, 8000), rng.uniform(0.0, 1.0, 8000)]
    pos = np.r_[water, walls]
    pos = np.c_[pos, np.zeros(pos.shape[0])]                 # (x, y, z) points
    w = np.r_[np.full(20000, 11.1e-6), np.full(8000, 0.62e-6)]
    grid = SliceGrid.initial(nx, ny, pos, 0.1)              # count quantiles: unbalanced
    xb, yb = cost_map_bounds(grid, pos[:, 0], pos[:, 1], w, lambda a: a, 0.1)
    grid.set_bounds(xb, yb)
    owner = grid.owner(pos)
    per = np.bincount(owner, weights=w, minlength=nx * ny)
    print(f"{nx}x{ny}: cost per piece / mean - 1 = {per / per.mean() - 1}")
    assert imbalance(per) < 0.01
    assert np.all(np.diff(xb) >= 0.1 - 1e-12)
    assert np.all(np.diff(yb, axis=1) >= 0.1 - 1e-12)


def test_place_records_the_round_and_drops_the_secant_history():
    grid = SliceGrid(2, 1, [0.0, 2.0, 4.0], [[0.0, 1.0], [0.0, 1.0]], 0.5)
    b = TimeBalancer(grid)
    b.update([1.0, 3.0])
    assert b._prev_x is not None
    b.place([0.0, 1.5, 4.0], [[0.0, 1.0], [0.0, 1.0]], [2.0, 1.0])
    assert b.history[-1] == pytest.approx(2.0 / 1.5 - 1.0)
    assert b._prev_x is None and b.grid.x_bounds[1] == 1.5
    s = b.state()
    b2 = TimeBalancer(SliceGrid(2, 1, [0.0, 2.0, 4.0], [[0.0, 1.0], [0.0, 1.0]], 0.5))
    b2.load_state(s)
    assert b2.placement == "map" and b2.map_lead == 0.5
    with pytest.raises(ValueError, match="placement"):
        TimeBalancer(grid, placement="exact")



@pytest.mark.parametrize("nx, ny", [(2, 2), (4, 1)])
def test_cost_map_balances_an_uneven_static_field_in_one_round(nx, ny):
    """The simulator's model of the default placement: one round on the cost map brings the
    uneven static field below the 5 % the secant needs up to 20 rounds for (what is left
    is the ghost and message cost the map does not weigh)."""
    scene = _uneven_scene()
    grid = SliceGrid.initial(nx, ny, scene.positions, 0.5, weights=scene.counts.sum(axis=1))
    r = run_balancer(grid, scene, COST, "map", rounds=1)
    print(f"{nx}x{ny}: {r['imbalance']}")
    assert r["imbalance"][0] > 0.3 and r["imbalance"][1] < 0.05


def test_balanced_cuts_widen_the_end_pieces_by_the_ghosts_they_do_not_receive():
    """Uniform cost density rho and ghost density gamma on [0, L], m pieces, halo H: an end
    piece has one cut and an inner piece two, so equal times w_e rho + gamma H = w_i rho +
    2 gamma H give w_e = w_i + gamma H / rho, with 2 w_e + (m - 2) w_i = L. For L = 100,
    m = 4, gamma / rho = 1/2, H = 5: w_e = 26.25, w_i = 23.75; without ghosts 25 each."""
    from nearshore.balance import balanced_cuts
    rho, gamma = np.ones(2048), np.full(2048, 0.5)
    b = balanced_cuts(rho, gamma, 0.0, 100.0, 4, 5.0)
    assert np.allclose(b, [0.0, 26.25, 50.0, 73.75, 100.0], atol=1e-6)
    assert np.allclose(balanced_cuts(rho, 0 * gamma, 0.0, 100.0, 4, 5.0),
                       [0.0, 25.0, 50.0, 75.0, 100.0], atol=1e-6)


@pytest.mark.parametrize("nx, ny", [(8, 1), (4, 2)])
def test_cost_map_with_the_ghosts_equalises_compute_plus_ghost_exchange(nx, ny):
    """Issue 16's "computation + communication": on a beach (water depth, so cost, falling
    with x) whose ghosts are 17-20 % of a piece's time (the seed-size site's were 14-25 %),
    the map of the compute alone leaves the pieces 9.1 % (8 x 1) and 4.9 % (4 x 2) apart
    (end pieces have one cut, inner ones two, and the cuts lie in water of different
    depth); weighing what each particle costs as a ghost within the halo beyond a cut
    brings them to 0.8 % and 0.5 % (balance_sim's piece times: sent and received ghosts at
    half the per-ghost cost each, no message latency)."""
    from nearshore.balance import cost_map_bounds
    from nearshore.balance_sim import CostModel, Scene
    rng = np.random.default_rng(1)
    pts = np.column_stack([rng.uniform(0, 100, 60000), rng.uniform(0, 40, 60000)])
    counts = np.zeros((60000, 5))
    counts[:, 0] = 20 * np.clip(1.0 - pts[:, 0] / 120, 0.05, None)
    counts[:, 4] = 2
    scene = Scene(pts, counts)
    c_g = 0.5e-6        # per ghost received (the run's fitted cost); CostModel: sent + received
    cost = CostModel(fluid=1e-6, surface=1e-6, near_wall=1e-6, wall_wet=0.6e-6, wall_dry=0.6e-6,
                     ghost=0.5 * c_g, message=0.0)
    w = scene.counts @ cost.per_class()
    got = {}
    for name, ghost in (("compute", None), ("ghosts", c_g * scene.counts.sum(axis=1))):
        grid = SliceGrid.initial(nx, ny, scene.positions, 3.0)
        grid.set_bounds(*cost_map_bounds(grid, scene.positions[:, 0], scene.positions[:, 1], w,
                                         lambda a: a, grid.halo, ghost=ghost))
        t = piece_times(grid, scene, cost)
        got[name] = (t["imbalance"], float((t["comm"] / t["total"]).mean()))
    print(f"{nx}x{ny}: {got}")
    assert got["compute"][1] > 0.15                # the ghosts matter here
    assert got["compute"][0] > 0.04
    assert got["ghosts"][0] < 0.01 and got["ghosts"][0] < got["compute"][0] / 5
