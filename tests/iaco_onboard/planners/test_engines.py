"""The two colony engines (compiled numba kernel, numpy fallback), the walk shortcut, the
composable stop conditions, and the exactness of IACO on U-trap maps."""

import dataclasses
import math

import numpy as np
import pytest

from bench.mapgen import utrap_map
from iaco_onboard.grid import DIR_COST, MoveRule, OccupancyGrid, move_mask, validate_path
from iaco_onboard.maps import load_literature
from iaco_onboard.planners import accel, aco, astar, colony, iaco
from iaco_onboard.planners.base import (AnyOf, IterationBudget, NoImprovement, PlanStatus, Termination,
                                        TimeBudget)

ENGINES = [pytest.param("numpy", id="numpy"),
           pytest.param("compiled", id="compiled",
                        marks=pytest.mark.skipif(not accel.available(), reason="numba not installed"))]
QUICK = iaco.IacoParams(ants=20, iterations=10)


def map1(maps_dir):
    return load_literature(maps_dir / "literature" / "winsleo_traditional_map1.txt").grid


@pytest.mark.parametrize("engine", ENGINES)
def test_valid_and_seed_deterministic_per_engine(maps_dir, engine):
    g = map1(maps_dir)
    p = dataclasses.replace(QUICK, engine=engine)
    a = iaco.plan(g, (0, 0), (19, 19), "cornercut", p, rng=7)
    b = iaco.plan(g, (0, 0), (19, 19), "cornercut", p, rng=np.random.default_rng(7))
    assert a.extras["engine"] == engine
    assert a.ok and validate_path(g, a.path, "cornercut") is None
    assert a.path == b.path and a.history == b.history
    assert (a.extras["pheromone"] == b.extras["pheromone"]).all()
    others = {iaco.plan(g, (0, 0), (19, 19), "cornercut", p, rng=s).history for s in range(8, 12)}
    assert len(others) > 1                                   # the seed matters
    grid, s, e = utrap_map(3)
    for seed in range(3):
        r = iaco.plan(grid, s, e, "strict", p, rng=seed)
        assert r.ok and validate_path(grid, r.path, "strict") is None
        assert r.length >= astar.plan(grid, s, e, "strict").length - 1e-9
    ar = aco.plan(g, (0, 0), (19, 19), "cornercut", aco.AcoParams(ants=10, iterations=5, engine=engine), rng=1)
    assert ar.ok and validate_path(g, ar.path, "cornercut") is None and ar.extras["engine"] == engine


@pytest.mark.parametrize("engine", ENGINES)
def test_restart_mode_per_engine(engine):
    occ = np.zeros((7, 9), bool)
    occ[1:6, 4] = True
    occ[1, 2:5] = occ[5, 2:5] = True          # a U open to the left, the goal behind it
    g = OccupancyGrid(occ)
    p = iaco.IacoParams(ants=15, iterations=6, discard_deadlocked=False, engine=engine)
    r = iaco.plan(g, (3, 1), (3, 8), "strict", p, rng=0)
    assert r.ok and validate_path(g, r.path, "strict") is None
    assert all(h.ants_discarded == 0 for h in r.history)


@pytest.mark.parametrize("engine", ENGINES)
def test_pheromone_bookkeeping_matches_eqs_6_and_8(engine):
    """A 1x3 corridor: every ant walks the same 2 steps, so Eqs 6/8-10 plus the elite deposit
    give the pheromone in closed form (the compiled engine keeps evaporation as a scale)."""
    g = OccupancyGrid(np.zeros((1, 3), bool))
    p = iaco.IacoParams(ants=4, iterations=7, engine=engine)
    r = iaco.plan(g, (0, 0), (0, 2), "cornercut", p, rng=0)
    tau_path, tau_off, rho = p.tau0, p.tau0, p.rho_max
    for _ in range(p.iterations):
        dep = p.ants * 2.0 * p.q / 2.0 + p.elite_weight * p.q / 2.0   # phi = 1 + 1 (rank bonus)
        tau_path = (1 - rho) * tau_path + dep
        tau_off = (1 - rho) * tau_off
        rho = max(p.c * rho, p.rho_min)
    ph = r.extras["pheromone"]
    east = 2                                  # DIRECTIONS index of (0, +1)
    assert DIR_COST[east] == 1.0
    assert ph[0, 0, east] == pytest.approx(tau_path, rel=1e-9)
    assert ph[0, 1, east] == pytest.approx(tau_path, rel=1e-9)
    assert ph[0, 1, 6] == pytest.approx(tau_off, rel=1e-9)    # never walked: evaporation only


def test_unknown_engine_rejected():
    with pytest.raises(Exception, match="engine"):
        iaco.IacoParams(engine="gpu").validate()
    with pytest.raises(ValueError, match="engine"):
        accel.resolve("fast")


# ---------------------------------------------------------------- stop conditions
@pytest.mark.parametrize("engine", ENGINES)
def test_stop_conditions_compose(maps_dir, engine):
    g = map1(maps_dir)
    p = dataclasses.replace(iaco.IacoParams(), engine=engine)
    r = iaco.plan(g, (0, 0), (19, 19), "cornercut", p, rng=0, termination=IterationBudget(7))
    assert r.ok and r.iterations == 7 and r.extras["stop_reason"] == "iterations"
    r = iaco.plan(g, (0, 0), (19, 19), "cornercut", p, rng=0, termination=NoImprovement(4))
    assert r.ok and r.extras["stop_reason"] == "stagnation" and r.iterations == r.first_best_iteration + 4
    assert r.iterations < 100
    ticks = iter(range(10_000))
    both = TimeBudget(5, clock=lambda: next(ticks)) | NoImprovement(50)
    assert isinstance(both, AnyOf) and len((both | IterationBudget(3)).conditions) == 3
    r = iaco.plan(g, (0, 0), (19, 19), "cornercut", p, rng=0, termination=both)
    assert r.status is PlanStatus.TIMEOUT and r.extras["stop_reason"] == "timeout" and r.iterations == 4
    assert r.path and validate_path(g, r.path, "cornercut") is None
    calls = []
    cancel = Termination(cancel=lambda: len(calls) >= 2 or calls.append(1) and False)
    r = iaco.plan(g, (0, 0), (19, 19), "cornercut", p, rng=0, termination=cancel)
    assert r.status is PlanStatus.TIMEOUT and r.extras["stop_reason"] == "cancelled" and r.iterations == 2
    # the same seed stopped earlier is a prefix of the longer run
    full = iaco.plan(g, (0, 0), (19, 19), "cornercut", p, rng=0)
    part = iaco.plan(g, (0, 0), (19, 19), "cornercut", p, rng=0, termination=IterationBudget(7))
    assert full.history[:7] == part.history


def test_no_improvement_waits_for_a_solution():
    assert NoImprovement(3).check(iaco_progress(iteration=9, stagnant=9, solved=False)) is None
    assert NoImprovement(3).check(iaco_progress(iteration=9, stagnant=3, solved=True)) == "stagnation"
    assert IterationBudget(2).check(iaco_progress(iteration=1)) is None


def iaco_progress(**kw):
    from iaco_onboard.planners.base import Progress
    return Progress(**kw)


# ---------------------------------------------------------------- kernels vs reference code
def _random_walks(rng, grid, rule, n_walks, start, goal):
    """Self-avoiding random walks start->goal (biased towards the goal), as flat indices."""
    rows, cols = grid.shape
    geo = colony.build_geometry(grid, start, goal, move_mask(grid.occupied, rule))
    n = rows * cols
    out = []
    while len(out) < n_walks:
        p, seen = [geo.start], {geo.start}
        while p[-1] != geo.goal:
            nb = [int(v) for v in geo.nbr[p[-1], :8] if v != n and v not in seen]
            if not nb:
                break
            gr, gc = divmod(geo.goal, cols)
            w = np.array([1.0 / (1.0 + math.hypot(v // cols - gr, v % cols - gc)) ** 2 for v in nb])
            v = nb[rng.choice(len(nb), p=w / w.sum())]
            p.append(v)
            seen.add(v)
        if p[-1] == geo.goal:
            out.append(p)
    return geo, out


def test_numpy_walk_shortcut_is_taut_and_never_longer():
    rng = np.random.default_rng(0)
    occ = np.random.default_rng(1).random((9, 9)) < 0.15
    occ[0, 0] = occ[8, 8] = False
    g = OccupancyGrid(occ)
    if not astar.plan(g, (0, 0), (8, 8), "strict").ok:
        pytest.skip("fixture map disconnected")
    geo, walks = _random_walks(rng, g, MoveRule.STRICT, 12, (0, 0), (8, 8))
    n, cols = 81, 9
    t = max(len(w) for w in walks) + 2
    pos = np.full((t + 1, len(walks)), n, dtype=np.intp)
    dirs = np.zeros((t, len(walks)), dtype=np.intp)
    for k, w in enumerate(walks):
        pos[: len(w), k] = w
        dirs[: len(w) - 1, k] = colony._dirs_of(np.asarray(w), cols)
        dirs[len(w) - 1, k] = 8
    colony._prune_walks(pos, dirs, t, np.arange(len(walks)), np.zeros(len(walks), dtype=np.intp), geo.nbr, geo.goal, cols)
    shortened = 0
    for k, w in enumerate(walks):
        col = pos[:, k]
        p = col[: np.argmax(col == geo.goal) + 1].tolist()
        assert p[0] == w[0] and p[-1] == w[-1] and set(p) <= set(w)
        cells = [divmod(v, cols) for v in p]
        assert validate_path(g, cells, "strict") is None
        # taut: no node has a later, non-consecutive node one legal move away
        for i, v in enumerate(p):
            later = set(p[i + 2:])
            assert not later & set(geo.nbr[v, :8].tolist()), (k, i)
        assert colony._path_len(p, cols) <= colony._path_len(w, cols) + 1e-12
        shortened += len(p) < len(w)
        np.testing.assert_array_equal(dirs[: len(p) - 1, k], colony._dirs_of(np.asarray(p), cols))
    assert shortened > 0


@pytest.mark.skipif(not accel.available(), reason="numba not installed")
def test_compiled_kernels_match_the_reference_code():
    jit = accel.kernels()
    rng = np.random.default_rng(2)
    occ = np.random.default_rng(3).random((10, 10)) < 0.15
    occ[0, 0] = occ[9, 9] = False
    g = OccupancyGrid(occ)
    if not astar.plan(g, (0, 0), (9, 9), "strict").ok:
        pytest.skip("fixture map disconnected")
    geo, walks = _random_walks(rng, g, MoveRule.STRICT, 10, (0, 0), (9, 9))
    n, cols = 100, 10
    nbr = geo.nbr.astype(np.int64)
    tok = np.zeros(n + 1, dtype=np.int64)
    where = np.zeros(n + 1, dtype=np.int64)
    child = np.zeros(2 * (n + 1), dtype=np.int64)
    stamp = 0
    # the compiled shortcut equals the numpy one
    for w in walks:
        nodes = np.asarray(w + [0], dtype=np.int64)
        dd = np.zeros(len(w) + 1, dtype=np.int64)
        dd[: len(w) - 1] = colony._dirs_of(np.asarray(w), cols)
        stamp += 2
        k = jit._prune(nodes, dd, 0, len(w), nbr, tok, stamp, where)
        pos = np.full((len(w) + 2, 1), n, dtype=np.intp)
        pos[: len(w), 0] = w
        dirs = np.zeros((len(w) + 1, 1), dtype=np.intp)
        colony._prune_walks(pos, dirs, len(w) + 1, np.array([0]), np.array([0]), geo.nbr, geo.goal, cols)
        ref = pos[: np.argmax(pos[:, 0] == geo.goal) + 1, 0].tolist()
        assert nodes[:k].tolist() == ref
        assert dd[: k - 1].tolist() == colony._dirs_of(np.asarray(ref), cols).tolist()
    # the compiled node crossover equals node_crossover (Section 4.4)
    improved = 0
    for a in walks:
        for b in walks:
            stamp += 2
            nc, cl = jit._crossover(np.asarray(a, dtype=np.int64), len(a), np.asarray(b, dtype=np.int64), len(b),
                                    cols, tok, stamp, where, child)
            ref, ref_len = colony.node_crossover(a, b, cols)
            if nc < 0:
                assert ref == a
            else:
                assert child[:nc].tolist() == ref and cl == pytest.approx(ref_len, abs=1e-9)
                improved += ref_len < colony._path_len(a, cols) - 1e-9
    assert improved > 0
    # the compiled distance field and reachability equal the reference ones
    d_ref = astar.distance_field(g, (9, 9), "strict").reshape(-1)
    d_jit = jit.distance_field(nbr, geo.cost9.astype(float), geo.goal)
    assert np.array_equal(np.isinf(d_ref), np.isinf(d_jit))
    np.testing.assert_allclose(d_jit[np.isfinite(d_ref)], d_ref[np.isfinite(d_ref)], atol=1e-9)
    assert np.array_equal(jit.reachable(nbr, geo.start), colony.reachable(geo))


# ---------------------------------------------------------------- exactness
@pytest.mark.skipif(not accel.available(), reason="numba not installed (the numpy engine takes ~0.5 s a map)")
def test_exact_on_most_u_trap_maps():
    """Random 20-30 cell maps with U-traps, strict rule: the default IACO (walk shortcut,
    crossover, elite) finds A*'s optimum on most; the bench measures the rate on 30."""
    hits, ratios = 0, []
    for seed in range(12):
        g, s, e = utrap_map(seed)
        ref = astar.plan(g, s, e, "strict").length
        r = iaco.plan(g, s, e, "strict", rng=seed)
        assert r.ok and validate_path(g, r.path, "strict") is None
        ratios.append(r.length / ref)
        hits += r.length <= ref + 1e-6
    assert hits >= 10 and np.mean(ratios) <= 1.01, (hits, ratios)


@pytest.mark.parametrize("engine", ENGINES)
@pytest.mark.parametrize("change", [{"alpha": 2.0}, {"crossover_every_iteration": False}, {"heuristic": "geodesic"},
                                    {"prune_paths": False}, {"adaptive_rho": False, "rank_bonus": False}])
def test_settings_run_on_both_engines(maps_dir, engine, change):
    g = load_literature(maps_dir / "literature" / "winsleo_improved_map2.txt").grid
    p = dataclasses.replace(QUICK, engine=engine, **change)
    r = iaco.plan(g, (0, 0), (19, 19), "cornercut", p, rng=2)
    assert r.ok and validate_path(g, r.path, "cornercut") is None and r.extras["engine"] == engine
    base = iaco.plan(g, (0, 0), (19, 19), "cornercut", dataclasses.replace(QUICK, engine=engine), rng=2)
    assert r.history != base.history                      # the setting reaches the engine
    assert np.isfinite(r.extras["pheromone"]).all() and (r.extras["pheromone"] > 0).all()


def test_a_background_load_is_waited_for_before_the_kernels_are_handed_out(monkeypatch):
    """The process shell may start loading the kernels on a thread; kernels() waits for that
    load (a solve's time budget must not pay for it) and does not start a second one."""
    calls = []

    def start(fn):
        calls.append("started")
        def wait():
            calls.append("waited")
            fn()
        return wait

    monkeypatch.setattr(accel, "_wait_loading", None)
    accel.load_in_background(start)
    assert calls == ["started"]
    k = accel.kernels()
    assert calls[:2] == ["started", "waited"]
    assert (k is not None) == accel.available()
