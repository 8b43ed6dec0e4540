"""The learning algorithms on hand-built cases and scripted fitness sequences (no physics)."""
from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from iaes_jax.algos import ConfigError, configure, iaes, inert_parameters, one_plus_one, when_acts
from iaes_jax.algos.common import generation_keys, sigma_on_failure, trend, window_mean, window_push

STATIC = iaes.Static(genome_size=3, epitope_size=4, max_regions=3, hof_capacity=3)
ask = jax.jit(iaes.ask, static_argnums=4)
tell = jax.jit(iaes.tell, static_argnums=5)


def params(**overrides):
    return iaes.make_params(configure("iaes", {"hof_capacity": 3, **overrides}).params)


def keys(g, seed=0):
    return generation_keys(jax.random.key(seed), g)


def step(state, epitope, fitness, p, g, static=STATIC):
    state, choice, genome = ask(state, jnp.asarray(epitope, jnp.float32), keys(g), p, static)
    state, decision = tell(state, choice, jnp.float32(fitness), keys(g), p, static)
    return state, decision, genome


def window(values, capacity=5):
    """A right-aligned window holding ``values`` (oldest first)."""
    buf = np.zeros(capacity, np.float32)
    if values:
        buf[-len(values):] = values
    return jnp.asarray(buf), jnp.int32(len(values))


# ----------------------------------------------------------------------------
# common parts


def test_trend_exact_values():
    delta = 0.02  # 1e-3 * T with T = 20
    up = trend(*window([1.0, 2.0, 3.0]), delta)
    assert float(up) == pytest.approx(1.0 * 2 / (2 + delta), rel=1e-6)
    assert float(trend(*window([3.0, 2.0, 1.0]), delta)) == pytest.approx(-2 / 2.02, rel=1e-6)
    assert float(trend(*window([4.0]), delta)) == 0.0
    assert float(trend(*window([]), delta)) == 0.0
    assert float(trend(*window([5.0, 5.0, 5.0, 5.0]), delta)) == 0.0
    ys = [10.0, 8.0, 6.0, 4.0, 1.0]
    slope = np.polyfit(np.arange(5), ys, 1)[0]
    assert float(trend(*window(ys), delta)) == pytest.approx(slope * 4 / (np.mean(ys) + delta), rel=1e-5)
    # negative levels use |mean|
    assert float(trend(*window([-3.0, -2.0, -1.0]), delta)) == pytest.approx(2 / 2.02, rel=1e-6)


def test_windows_are_independent_of_their_capacity():
    ys = [0.3, 1.7, -0.2, 2.5]
    for f in (trend, ):
        a = f(*window(ys, 5), 0.02)
        b = f(*window(ys, 9), 0.02)
        assert np.asarray(a).tobytes() == np.asarray(b).tobytes()
    assert np.asarray(window_mean(*window(ys, 5))).tobytes() == np.asarray(window_mean(*window(ys, 12))).tobytes()


def test_window_push_keeps_the_last_lambda_values():
    values, count = window([], 5)
    for x in range(1, 8):
        values, count = window_push(values, count, jnp.float32(x), 3)
    assert int(count) == 3
    assert float(window_mean(values, count)) == pytest.approx(6.0)
    np.testing.assert_array_equal(values, [3, 4, 5, 6, 7])


def test_sigma_cycle_doubles_caps_and_returns_to_the_minimum():
    s, seen = jnp.float32(0.01), []
    for _ in range(11):
        s = sigma_on_failure(s, 0.01, 4.0)
        seen.append(float(s))
    np.testing.assert_allclose(seen, [0.02, 0.04, 0.08, 0.16, 0.32, 0.64, 1.28, 2.56, 4.0, 0.01, 0.02], rtol=1e-6)


# ----------------------------------------------------------------------------
# iAES: recognition and creation


def test_region_creation_and_recognition():
    p = params(epsilon=0.45, p_reeval=0.0)
    state = iaes.init(keys(0), p, STATIC)
    epitopes = [[0, 0, 0, 0], [0.1, 0, 0, 0], [1, 0, 0, 0], [0.6, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0]]
    regions, created, evicted, n_regions = [], [], [], []
    for g, ep in enumerate(epitopes):
        state, d, _ = step(state, ep, 1.0, p, g)
        regions.append(int(d.region)); created.append(bool(d.created))
        evicted.append(bool(d.region_evicted)); n_regions.append(int(d.n_regions))
    assert regions == [0, 0, 1, 1, 2, 0]
    assert created == [True, False, True, False, True, True]
    assert evicted == [False, False, False, False, False, True]  # K = 3 full: region 0 (lowest C, lowest index)
    assert n_regions == [1, 1, 2, 2, 3, 3]
    np.testing.assert_array_equal(state.regions.paratope, [[0, 0, 1, 0], [1, 0, 0, 0], [0, 1, 0, 0]])
    np.testing.assert_array_equal(state.regions.valid, [[1, 0, 0], [1, 0, 0], [1, 0, 0]])
    np.testing.assert_array_equal(state.regions.visits, [1, 2, 1])


def test_eviction_takes_the_region_with_the_weakest_champion():
    p = params(epsilon=0.3, p_reeval=0.0)
    state = iaes.init(keys(0), p, STATIC)
    for g, ep in enumerate([[0, 0, 0, 0], [1, 0, 0, 0], [0, 1, 0, 0]]):
        state, _, _ = step(state, ep, 1.0, p, g)
    state = state._replace(regions=state.regions._replace(
        concentration=state.regions.concentration.at[:, 0].set(jnp.array([12.0, 3.0, 7.0]))))
    state, d, _ = step(state, [0, 0, 1, 0], 1.0, p, 3)
    assert int(d.region) == 1 and bool(d.region_evicted)


def test_the_first_generation_runs_the_new_champion():
    p = params()
    state = iaes.init(keys(0), p, STATIC)
    state, choice, genome = ask(state, jnp.zeros(4), keys(0), p, STATIC)
    assert bool(choice.created) and bool(choice.ran_champion)
    np.testing.assert_array_equal(genome, choice.row.genome[0])
    assert np.all(np.abs(np.asarray(genome)) <= 1.0)


def test_stimulation_selection_prefers_a_strong_champion():
    p = params(epsilon=0.5, select="stimulation", p_reeval=0.0)
    state = iaes.init(keys(0), p, STATIC)
    for g, ep in enumerate([[0, 0, 0, 0], [0.6, 0, 0, 0]]):
        state, _, _ = step(state, ep, 1.0, p, g)
    # epitope 0.25 from region 0 and 0.35 from region 1: nearest is 0, but region 1's champion is 4x stronger
    state = state._replace(regions=state.regions._replace(
        concentration=state.regions.concentration.at[:, 0].set(jnp.array([10.0, 40.0, 0.0]))))
    _, choice, _ = ask(state, jnp.array([0.25, 0, 0, 0]), keys(2), p, STATIC)
    assert int(choice.region) == 1  # 40 (1 - 0.35/0.5) = 12 > 10 (1 - 0.25/0.5) = 5
    _, choice, _ = ask(state, jnp.array([0.25, 0, 0, 0]), keys(2), params(epsilon=0.5), STATIC)
    assert int(choice.region) == 0


def test_new_region_can_copy_the_nearest_champion():
    p = params(epsilon=0.3, new_region_genome="copy")
    state = iaes.init(keys(0), p, STATIC)
    state, _, _ = step(state, [0, 0, 0, 0], 1.0, p, 0)
    state, d, genome = step(state, [1, 0, 0, 0], 1.0, p, 1)
    assert bool(d.created)
    np.testing.assert_array_equal(genome, state.regions.genome[0, 0])


# ----------------------------------------------------------------------------
# iAES-HoF: promotion


def _region_after(fitnesses, p, static=STATIC):
    """One region driven through a scripted fitness sequence at a fixed epitope."""
    state = iaes.init(keys(0), p, static)
    decisions = []
    for g, f in enumerate(fitnesses):
        state, d, _ = step(state, [0.5, 0.5, 0.5, 0.5], f, p, g, static)
        decisions.append(d)
    return state, decisions


def test_promotion_fills_free_hof_slots_then_evicts():
    p = params(hof_size=3, p_reeval=0.0, beta=0.0)
    state, ds = _region_after([1.0, 2.0, 3.0], p)  # champion, then two winning mutants
    r = state.regions
    assert [bool(d.promoted) for d in ds] == [False, True, True]
    np.testing.assert_array_equal(r.valid[0], [True, True, True])
    assert int(r.champ[0]) == 2
    np.testing.assert_array_equal(r.champion_count[0], [1, 1, 1])
    np.testing.assert_array_equal(r.joined[0], [0, 1, 2])  # the region's visit of each promotion
    np.testing.assert_array_equal(r.champion_window[0, :, -1], [1.0, 2.0, 3.0])
    np.testing.assert_array_equal(r.concentration[0], [10.0, 10.0, 10.0])
    # a full HoF: the valid slot other than the champion with the lowest R goes
    worn = state._replace(regions=r._replace(resource=r.resource.at[0].set(jnp.array([5.0, 3.0, 20.0]))))
    s1, choice, genome = ask(worn, jnp.full(4, 0.5), keys(3), p, STATIC)
    assert not bool(choice.ran_champion)
    s1, d = tell(s1, choice, jnp.float32(4.0), keys(3), p, STATIC)
    assert bool(d.promoted) and bool(d.antibody_evicted)
    assert int(s1.regions.champ[0]) == 1
    np.testing.assert_array_equal(s1.regions.genome[0, 1], genome)
    np.testing.assert_array_equal(s1.regions.resource[0], [5.0, 20.0, 20.0])
    # equal R: lowest C goes; equal R and C: lowest index
    tied = state._replace(regions=r._replace(concentration=r.concentration.at[0].set(jnp.array([4.0, 8.0, 10.0]))))
    s2, d = step(tied, [0.5] * 4, 4.0, p, 3)[:2]
    assert int(s2.regions.champ[0]) == 0
    s3, d = step(state, [0.5] * 4, 4.0, p, 3)[:2]
    assert int(s3.regions.champ[0]) == 0


def test_iaes_promotion_replaces_the_champion():
    p = params(hof_size=1, p_reeval=0.0)
    state, ds = _region_after([1.0, 2.0, 0.5, 3.0], p)
    assert [bool(d.promoted) for d in ds] == [False, True, False, True]
    np.testing.assert_array_equal(state.regions.valid[0], [True, False, False])
    assert float(state.regions.champion_window[0, 0, -1]) == 3.0 and int(state.regions.champion_count[0, 0]) == 1
    assert float(state.regions.sigma[0]) == pytest.approx(0.01)  # sigma_min after the last success


def test_failures_cost_resource_and_run_the_sigma_cycle():
    p = params(hof_size=1, p_reeval=0.0, beta=0.0)
    state, ds = _region_after([5.0, 1.0, 1.0, 1.0], p)
    assert [bool(d.promoted) for d in ds] == [False, False, False, False]
    assert float(state.regions.resource[0, 0]) == 17.0
    np.testing.assert_allclose([float(d.sigma) for d in ds], [1.0, 2.0, 4.0, 0.01], rtol=1e-6)


# ----------------------------------------------------------------------------
# eq. C, eq. R, degradation, exhaustion and re-selection


def hand_region(p, champ=0, valid=(1, 1, 1), concentration=(10, 10, 10), resource=(20, 20, 20),
                champion_windows=((1.0,), (1.0,), (1.0,)), mutant_window=(), reeval=False, sigma=0.5,
                joined=(0, 0, 0), visits=0):
    """Region 0 of STATIC built by hand: genomes 0.1 * slot, mutant 0.9."""
    state = iaes.init(keys(0), p, STATIC)
    r = state.regions
    wc = np.zeros((3, 3, 5), np.float32)
    nc = np.zeros((3, 3), np.int32)
    for h, ws in enumerate(champion_windows):
        if ws:
            wc[0, h, -len(ws):] = ws
        nc[0, h] = len(ws)
    wm = np.zeros((3, 10), np.float32)
    if mutant_window:
        wm[0, -len(mutant_window):] = mutant_window
    r = r._replace(
        active=r.active.at[0].set(True), paratope=r.paratope.at[0].set(0.5), champ=r.champ.at[0].set(champ),
        reeval=r.reeval.at[0].set(reeval),
        sigma=r.sigma.at[0].set(sigma), mutant=r.mutant.at[0].set(0.9),
        valid=r.valid.at[0].set(jnp.array(valid, bool)),
        genome=r.genome.at[0].set(jnp.arange(3, dtype=jnp.float32)[:, None] * 0.1 * jnp.ones((3, 3))),
        concentration=r.concentration.at[0].set(jnp.array(concentration, jnp.float32)),
        resource=r.resource.at[0].set(jnp.array(resource, jnp.float32)),
        champion_window=jnp.asarray(wc), champion_count=jnp.asarray(nc),
        mutant_window=jnp.asarray(wm), mutant_count=r.mutant_count.at[0].set(len(mutant_window)),
        joined=r.joined.at[0].set(jnp.array(joined, jnp.int32)), visits=r.visits.at[0].set(visits),
    )
    return state._replace(regions=r)


def test_eq_c_stimulates_a_rising_champion_and_caps_it():
    p = params(hof_size=3, p_reeval=0.0)
    state = hand_region(p, reeval=True, champion_windows=((1.0, 2.0, 3.0, 4.0), (1.0,), (1.0,)))
    s, d, _ = step(state, [0.5] * 4, 5.0, p, 0)
    assert bool(d.ran_champion) and not bool(d.degraded)
    assert float(s.regions.concentration[0, 0]) == pytest.approx(13.0)  # trend 4 / 3.02 clipped to 1
    assert not bool(s.regions.reeval[0])
    np.testing.assert_array_equal(s.regions.mutant[0], state.regions.mutant[0])  # no new mutant
    near_cap = hand_region(p, reeval=True, concentration=(95, 10, 10),
                           champion_windows=((1.0, 2.0, 3.0, 4.0), (1.0,), (1.0,)))
    s, _, _ = step(near_cap, [0.5] * 4, 5.0, p, 0)
    assert float(s.regions.concentration[0, 0]) == 100.0  # C_cap = 10 C0
    flat = hand_region(p, reeval=True, champion_windows=((5.0, 5.0, 5.0, 5.0), (1.0,), (1.0,)))
    s, _, _ = step(flat, [0.5] * 4, 5.0, p, 0)
    assert float(s.regions.concentration[0, 0]) == 10.0
    off = params(hof_size=3, p_reeval=0.0, use_concentration=False)
    s, _, _ = step(hand_region(off, reeval=True, champion_windows=((1.0, 2.0, 3.0, 4.0), (1.0,), (1.0,))),
                   [0.5] * 4, 5.0, off, 0)
    assert float(s.regions.concentration[0, 0]) == 10.0


def test_eq_r_gives_resource_back_to_a_rising_lineage():
    p = params(hof_size=1, p_reeval=0.0, beta=3.0)
    ms = [1.0, 1.5, 2.0, 2.5]
    state = hand_region(p, valid=(1, 0, 0), resource=(10, 0, 0), champion_windows=((9.0,), (), ()),
                        mutant_window=tuple(ms))
    s, d, _ = step(state, [0.5] * 4, 3.0, p, 0)  # fails against 9
    assert bool(d.ran_champion) is False and not bool(d.promoted)
    ys = ms + [3.0]
    lm = np.polyfit(np.arange(5), ys, 1)[0] * 4 / (np.mean(ys) + 0.02)
    assert float(s.regions.resource[0, 0]) == pytest.approx(min(20.0, 10 - 1 + 3.0 * lm), rel=1e-5)
    falling = hand_region(p, valid=(1, 0, 0), resource=(10, 0, 0), champion_windows=((9.0,), (), ()),
                          mutant_window=(4.0, 3.0, 2.0))
    s, _, _ = step(falling, [0.5] * 4, 1.0, p, 0)
    assert float(s.regions.resource[0, 0]) == 9.0  # only the failure's cost


def test_degradation_reselects_by_concentration():
    p = params(hof_size=3, p_reeval=0.0)
    state = hand_region(p, reeval=True, concentration=(10, 7, 9), resource=(20, 5, 0),
                        champion_windows=((10.0, 8.0, 6.0, 4.0), (2.0,), (3.0,)))
    s, d, _ = step(state, [0.5] * 4, 1.0, p, 0)
    assert bool(d.ran_champion) and bool(d.degraded) and not bool(d.exhausted)
    r = s.regions
    assert int(r.champ[0]) == 1  # slot 2 has the higher C but no resource left
    assert int(r.champion_count[0, 1]) == 0 and bool(r.reeval[0])
    assert float(r.concentration[0, 0]) == pytest.approx(7.0)  # suppressed: 10 (1 - 0.3)
    expected = np.clip(0.1 + 0.5 * np.asarray(jax.random.normal(keys(0).mutate, (3,))), -4, 4)
    np.testing.assert_allclose(r.mutant[0], expected, rtol=1e-6)


def test_exhaustion_reselects_the_most_concentrated():
    p = params(hof_size=3, p_reeval=0.0, beta=0.0)
    state = hand_region(p, concentration=(10, 7, 9), resource=(1, 5, 2),
                        champion_windows=((9.0,), (2.0,), (3.0,)))
    s, d, _ = step(state, [0.5] * 4, 1.0, p, 0)
    assert bool(d.exhausted) and not bool(d.promoted)
    assert int(s.regions.champ[0]) == 2 and int(s.regions.champion_count[0, 2]) == 0
    assert bool(s.regions.reeval[0])
    # without concentrations the choice falls to the lowest index
    off = params(hof_size=3, p_reeval=0.0, beta=0.0, use_concentration=False)
    s, _, _ = step(hand_region(off, concentration=(10, 10, 10), resource=(1, 5, 2),
                               champion_windows=((9.0,), (2.0,), (3.0,))), [0.5] * 4, 1.0, off, 0)
    assert int(s.regions.champ[0]) == 1


def test_exhaustion_without_a_hall_of_fame_restarts_the_champion():
    p = params(hof_size=1, p_reeval=0.0, beta=0.0)
    state = hand_region(p, valid=(1, 0, 0), resource=(1, 0, 0), champion_windows=((9.0,), (), ()), sigma=2.0)
    s, d, _ = step(state, [0.5] * 4, 1.0, p, 0)
    r = s.regions
    assert bool(d.exhausted) and int(r.champ[0]) == 0
    assert float(r.resource[0, 0]) == 20.0 and float(r.sigma[0]) == 1.0  # R_max, sigma_init
    assert int(r.champion_count[0, 0]) == 0 and bool(r.reeval[0])
    off = params(hof_size=1, p_reeval=0.0, beta=0.0, use_resource=False)
    s, d, _ = step(hand_region(off, valid=(1, 0, 0), resource=(1, 0, 0), champion_windows=((9.0,), (), ())),
                   [0.5] * 4, 1.0, off, 0)
    assert not bool(d.exhausted) and float(s.regions.resource[0, 0]) == 1.0


def _degrade(p, **region):
    """One champion evaluation of F = 1 that degrades the champion of a hand-built region."""
    state = hand_region(p, reeval=True, **{"champion_windows": ((10.0, 8.0, 6.0, 4.0), (2.0,), (3.0,)), **region})
    s, d, _ = step(state, [0.5] * 4, 1.0, p, 0)
    assert bool(d.ran_champion) and bool(d.degraded)
    return s.regions


def test_reselect_window_mean_takes_the_best_stored_window():
    # candidates 1 and 2 (slot 0 degrades): C says 1, the stored windows (2.0) and (3.0, 1.0, 5.0) say 2
    region = dict(concentration=(10, 9, 7), champion_windows=((10.0, 8.0, 6.0, 4.0), (2.0,), (3.0, 1.0, 5.0)))
    by_c = _degrade(params(hof_size=3, p_reeval=0.0), **region)
    assert int(by_c.champ[0]) == 1
    r = _degrade(params(hof_size=3, p_reeval=0.0, reselect="window_mean"), **region)
    assert int(r.champ[0]) == 2
    np.testing.assert_array_equal(r.champion_count[0], [5, 1, 0])  # the new champion's window emptied
    assert bool(r.reeval[0])
    # equal means: the lowest index; no resource: not a candidate
    tie = _degrade(params(hof_size=3, p_reeval=0.0, reselect="window_mean"),
                   champion_windows=((10.0, 8.0, 6.0, 4.0), (3.0,), (1.0, 5.0)))
    assert int(tie.champ[0]) == 1
    poor = _degrade(params(hof_size=3, p_reeval=0.0, reselect="window_mean"), resource=(20, 20, 0), **region)
    assert int(poor.champ[0]) == 1


def test_reselect_newest_takes_the_latest_promotion():
    p = params(hof_size=3, p_reeval=0.0, reselect="newest")
    assert int(_degrade(p, concentration=(10, 9, 7), joined=(0, 3, 5)).champ[0]) == 2
    assert int(_degrade(p, concentration=(10, 7, 9), joined=(0, 5, 3)).champ[0]) == 1
    assert int(_degrade(p, joined=(8, 0, 0)).champ[0]) == 1  # the champion itself is never a candidate
    # a full run: slots promoted at visits 1 and 2, then slot 2 (the champion) exhausts: slot 1 is newest
    s, ds = _region_after([1.0, 2.0, 3.0], params(hof_size=3, p_reeval=0.0, beta=0.0, R_max=1.0,
                                                    reselect="newest"))
    s, d, _ = step(s, [0.5] * 4, 0.0, params(hof_size=3, p_reeval=0.0, beta=0.0, R_max=1.0, reselect="newest"), 3)
    assert bool(d.exhausted) and int(s.regions.champ[0]) == 1
    np.testing.assert_array_equal(s.regions.joined[0], [0, 1, 2])


def test_degrade_min_window_sets_the_values_degradation_needs():
    windows = ((10.0, 8.0), (2.0,), (3.0,))  # + F = 1: three falling values
    for k, degraded in [(2, True), (3, True), (4, False)]:
        p = params(hof_size=3, p_reeval=0.0, degrade_min_window=k)
        s, d, _ = step(hand_region(p, reeval=True, champion_windows=windows), [0.5] * 4, 1.0, p, 0)
        assert bool(d.ran_champion) and bool(d.degraded) is degraded, k
        assert int(s.regions.champ[0]) == (1 if degraded else 0)
        np.testing.assert_array_equal(s.regions.champion_count[0], [3, 0, 1] if degraded else [3, 1, 1])
    p = params(hof_size=3, p_reeval=0.0, degrade_min_window=3)  # two values: too few for 3
    s, d, _ = step(hand_region(p, reeval=True, champion_windows=((10.0,), (2.0,), (3.0,))), [0.5] * 4, 1.0, p, 0)
    assert not bool(d.degraded)
    d2 = step(hand_region(params(hof_size=3, p_reeval=0.0), reeval=True, champion_windows=((10.0,), (2.0,), (3.0,))),
              [0.5] * 4, 1.0, params(hof_size=3, p_reeval=0.0), 0)[1]
    assert bool(d2.degraded)


def test_promoted_concentration_parent_inherits_the_champion_s():
    region = dict(valid=(1, 0, 0), concentration=(13, 0, 0), champion_windows=((1.0,), (), ()), visits=4)
    for switch, hof, expected in [("C0", 3, [13, 10, 0]), ("parent", 3, [13, 13, 0]),
                                  ("C0", 1, [10, 0, 0]), ("parent", 1, [13, 0, 0])]:
        p = params(hof_size=hof, p_reeval=0.0, promoted_concentration=switch)
        s, d, _ = step(hand_region(p, **region), [0.5] * 4, 5.0, p, 0)
        assert bool(d.promoted) and not bool(d.ran_champion)
        np.testing.assert_array_equal(s.regions.concentration[0], np.float32(expected))
        assert int(s.regions.champ[0]) == (1 if hof == 3 else 0)
        assert int(s.regions.joined[0, s.regions.champ[0]]) == 4  # promoted at the region's visit 4


def test_an_emptied_window_has_a_nan_estimate():
    p = params(hof_size=3, p_reeval=0.0)
    state = hand_region(p, reeval=True, champion_windows=((10.0, 8.0, 6.0, 4.0), (2.0,), (3.0,)))
    s, d, _ = step(state, [0.5] * 4, 1.0, p, 0)
    assert bool(d.degraded) and np.isnan(float(d.estimate))  # slot 1 took over with an empty window
    s, d, _ = step(s, [0.5] * 4, 6.0, p, 1)  # it is measured at the next visit
    assert bool(d.ran_champion) and float(d.estimate) == 6.0
    restart = params(hof_size=1, p_reeval=0.0, beta=0.0)
    s, d, _ = step(hand_region(restart, valid=(1, 0, 0), resource=(1, 0, 0), champion_windows=((9.0,), (), ())),
                   [0.5] * 4, 1.0, restart, 0)
    assert bool(d.exhausted) and np.isnan(float(d.estimate))


# ----------------------------------------------------------------------------
# the (1+1)-online EA and the reduction property


def scripted(family, p, static, epitopes, target, generations, seed=0):
    """Drive a family for ``generations`` with fitness = -|genome - target|^2 + noise: decisions and genomes."""
    run_key = jax.random.key(seed)

    def gen(state, g):
        k = generation_keys(run_key, g)
        state, choice, genome = family.ask(state, epitopes[g], k, p, static)
        f = -jnp.sum((genome - target) ** 2) + 0.05 * jax.random.normal(k.evaluate)
        state, d = family.tell(state, choice, f, k, p, static)
        return state, (d, genome, f)

    state0 = family.init(generation_keys(run_key, 0), p, static)
    return jax.lax.scan(gen, state0, jnp.arange(generations))


def test_one_plus_one_hand_built_sequence():
    p = one_plus_one.make_params(configure("one-plus-one", {"p_reeval": 0.0}).params)
    static = one_plus_one.Static(genome_size=3)
    state = one_plus_one.init(keys(0), p, static)
    seen = []
    for g, f in enumerate([1.0, 2.0, 0.5, 0.5, 3.0]):
        state, choice, genome = one_plus_one.ask(state, jnp.zeros(4), keys(g), p, static)
        state, d = one_plus_one.tell(state, choice, jnp.float32(f), keys(g), p, static)
        seen.append((bool(d.ran_champion), bool(d.promoted), float(d.estimate), round(float(d.sigma), 4)))
    assert seen == [(True, False, 1.0, 1.0), (False, True, 2.0, 0.01), (False, False, 2.0, 0.02),
                    (False, False, 2.0, 0.04), (False, True, 3.0, 0.01)]


@pytest.mark.slow
def test_iaes_reduces_to_the_one_plus_one_ea():
    """docs/algorithms.md section 3: one region, hof_size 1, lambda_ch 1, R_max inf, eta -inf, beta 0."""
    g = 400
    rng = np.random.default_rng(0)
    epitopes = jnp.asarray(rng.uniform(0, 1, (g, 4)), jnp.float32)
    target = jnp.array([0.5, -1.0, 2.0])
    reduced = iaes.make_params(configure("iaes", {"epsilon": np.inf, "lambda_ch": 1, "R_max": np.inf,
                                                  "eta": -np.inf, "beta": 0.0}).params)
    static = iaes.Static(genome_size=3, epitope_size=4, window_champion=1)
    _, (d_i, genome_i, f_i) = scripted(iaes, reduced, static, epitopes, target, g)
    base = one_plus_one.make_params(configure("one-plus-one").params)
    _, (d_o, genome_o, f_o) = scripted(one_plus_one, base, one_plus_one.Static(3), epitopes, target, g)
    np.testing.assert_array_equal(genome_i, genome_o)
    for field in ("ran_champion", "promoted", "estimate", "sigma"):
        np.testing.assert_array_equal(getattr(d_i, field), getattr(d_o, field))
    assert int(jnp.sum(d_o.promoted)) > 10 and int(jnp.sum(d_o.ran_champion)) > 50
    assert float(f_o[-50:].mean()) > float(f_o[:50].mean())  # it does optimise the scripted fitness


# ----------------------------------------------------------------------------
# invariants over long random runs with mixed parameters


def _mixed_params(n, rng):
    configs = []
    for i in range(n):
        configs.append(configure("iaes", {
            "epsilon": float(rng.choice([0.1, 0.3, 0.45, 0.65])), "hof_size": int(rng.integers(1, 5)),
            "hof_capacity": 4, "max_regions": 6, "alpha": float(rng.uniform(0, 1)), "beta": float(rng.uniform(0, 5)),
            "eta": float(rng.uniform(-1, 0)), "R_max": float(rng.choice([3.0, 20.0])),
            "p_reeval": float(rng.uniform(0, 0.5)), "select": str(rng.choice(["nearest", "stimulation"])),
            "new_region_genome": str(rng.choice(["random", "copy"])),
            "champion_estimate": str(rng.choice(["mean", "last"])),
            "use_concentration": bool(rng.integers(2)), "use_resource": bool(rng.integers(2)),
            "lambda_ch": int(rng.integers(1, 6)), "lambda_mut": int(rng.integers(2, 11)),
            "reselect": str(rng.choice(["concentration", "window_mean", "newest"])),
            "degrade_min_window": int(rng.integers(2, 5)),
            "promoted_concentration": str(rng.choice(["C0", "parent"])),
        }))
    stacked = jax.tree.map(lambda *xs: jnp.stack(xs), *[iaes.make_params(c.params) for c in configs])
    return configs, stacked


@pytest.mark.slow
def test_invariants_over_random_long_runs():
    rng = np.random.default_rng(1)
    n, g = 64, 600
    configs, p = _mixed_params(n, rng)
    static = iaes.make_static([c.params for c in configs], {"max_regions": 6, "hof_capacity": 4}, 3, 4, 20)
    centres = rng.uniform(0, 1, (8, 4))
    epitopes = np.clip(centres[rng.integers(0, 8, (n, g))] + rng.normal(0, 0.05, (n, g, 4)), 0, 1)
    walk = np.cumsum(rng.normal(0, 1, (n, g)), axis=1)  # fitness levels that drift up and down

    def run(p, eps, level, seed):
        run_key = jax.random.key(seed)

        def gen(state, xs):
            gi, ep, lv = xs
            k = generation_keys(run_key, gi)
            state, choice, genome = iaes.ask(state, ep, k, p, static)
            f = lv - 0.1 * jnp.sum(genome ** 2) + jax.random.normal(k.evaluate)
            state, d = iaes.tell(state, choice, f, k, p, static)
            r = state.regions
            valid_in = jnp.sum(r.valid, axis=1)
            ok = jnp.stack([
                jnp.all(r.concentration >= 0), jnp.all(r.concentration <= p.C_cap),
                jnp.all(r.resource <= p.R_max), jnp.all(valid_in <= p.hof_size),
                jnp.sum(r.active) <= static.max_regions,
                jnp.all(jnp.where(r.active, jnp.take_along_axis(r.valid, r.champ[:, None], 1)[:, 0], True)),
                jnp.all(jnp.where(r.active, valid_in >= 1, True)),
                jnp.all(jnp.abs(r.genome) <= p.weight_bound), jnp.all(jnp.abs(r.mutant) <= p.weight_bound),
                d.n_antibodies <= p.hof_size,
            ])
            return state, (ok, d)

        state0 = iaes.init(generation_keys(run_key, 0), p, static)
        return jax.lax.scan(gen, state0, (jnp.arange(g), eps, level))

    final, (ok, d) = jax.jit(jax.vmap(run))(p, jnp.asarray(epitopes, jnp.float32), jnp.asarray(walk, jnp.float32),
                                           jnp.arange(n))
    assert bool(jnp.all(ok)), np.argwhere(~np.asarray(ok))[:5]
    for leaf in jax.tree.leaves(final):
        if jnp.issubdtype(leaf.dtype, jnp.floating):
            assert bool(jnp.all(jnp.isfinite(leaf)))
    created, evicted = np.asarray(d.created).sum(1), np.asarray(d.region_evicted).sum(1)
    np.testing.assert_array_equal(created - evicted, np.asarray(d.n_regions)[:, -1])
    assert evicted.sum() > 0 and np.asarray(d.antibody_evicted).sum() > 0  # capacities were hit, and counted
    assert np.asarray(d.degraded).sum() > 0 and np.asarray(d.exhausted).sum() > 0 and np.asarray(d.promoted).sum() > 0


@pytest.mark.slow
def test_fewer_regions_as_epsilon_grows():
    rng = np.random.default_rng(2)
    g = 300
    epitopes = jnp.asarray(rng.uniform(0, 1, (g, 4)), jnp.float32)
    configs = [configure("iaes", {"epsilon": eps}).params for eps in (0.3, 0.45, 0.6, 0.65)]
    p = jax.tree.map(lambda *xs: jnp.stack(xs), *[iaes.make_params(c) for c in configs])
    static = iaes.Static(genome_size=3, epitope_size=4)
    _, (d, _, _) = jax.vmap(lambda q: scripted(iaes, q, static, epitopes, jnp.zeros(3), g))(p)
    counts = [int(c) for c in d.n_regions[:, -1]]
    assert counts == sorted(counts, reverse=True) and counts[0] > counts[-1]


# ----------------------------------------------------------------------------
# when each parameter can act (docs/algorithms.md section 3.11)


def test_inert_parameters_of_the_presets():
    rare_c = ("with hof_size = 1 and select = nearest C is read only by region eviction, when a new region is "
              "needed and all 32 region slots are in use")
    found = inert_parameters(configure("iaes"))
    assert {k: v.level for k, v in found.items()} == {
        "C0": "inert", "C_cap": "rare", "alpha": "rare", "use_concentration": "rare", "reselect": "inert",
        "promoted_concentration": "rare", "max_regions": "rare", "hof_capacity": "inert"}
    assert found["alpha"].reason == rare_c
    assert found["reselect"].reason == "hof_size = 1: a re-selection has no other antibody to choose"
    assert set(inert_parameters(configure("iaes-hof"))) == {"C0", "max_regions", "hof_capacity"}
    assert inert_parameters(configure("one-plus-one")) == {}
    assert set(when_acts("iaes")) == set(iaes.PARAMS) | set(iaes.CAPACITIES)
    assert set(when_acts("one-plus-one")) == set(one_plus_one.PARAMS)


# configurations and the values each flagged-inert key is changed to: every change must keep every bit
INERT_CASES = [
    {"p_reeval": 0.0, "hof_size": 3},
    {"use_resource": False, "hof_size": 3, "C_cap": 37.0, "lambda_mut": 1},
    {"epsilon": np.inf, "R_max": np.inf, "beta": 0.0, "alpha": 0.0, "C_cap": 37.0},
    {"lambda_ch": 1, "eta": -np.inf, "hof_size": 2, "C_cap": 37.0},
    {"hof_size": 3, "R_max": 4.0, "beta": 0.0, "eta": -np.inf, "lambda_ch": 3, "C_cap": 37.0},
]
CHANGED = {"alpha": 0.9, "C_cap": 13.0, "use_concentration": False, "promoted_concentration": "parent",
           "R_max": 3.0, "beta": 0.5, "lambda_mut": 4, "eta": 0.5, "degrade_min_window": 3, "lambda_ch": 2,
           "champion_estimate": "last", "reselect": "newest", "new_region_genome": "copy", "use_resource": True}


@pytest.mark.slow
def test_what_inert_parameters_names_changes_no_decision():
    base = {"epsilon": 0.3, "hof_capacity": 3, "max_regions": 3, "p_reeval": 0.3}
    pairs, configs = [], []
    for case in INERT_CASES:
        config = configure("iaes", {**base, **case})
        keys_ = [k for k, v in inert_parameters(config).items()
                 if v.level == "inert" and "rounding" not in v.reason and k in CHANGED]
        for key in keys_:
            pairs.append((len(configs), len(configs) + 1, key))
            configs += [config, configure("iaes", {**base, **case, key: CHANGED[key]})]
    assert {k for _, _, k in pairs} >= {"alpha", "C_cap", "use_concentration", "promoted_concentration", "R_max",
                                          "beta", "lambda_mut", "eta", "degrade_min_window", "lambda_ch",
                                          "champion_estimate", "reselect", "new_region_genome", "use_resource"}
    g = 300
    rng = np.random.default_rng(5)
    epitopes = jnp.asarray(np.clip(rng.uniform(0, 1, (5, 4))[rng.integers(0, 5, g)] + rng.normal(0, 0.05, (g, 4)),
                                   0, 1), jnp.float32)
    static = iaes.make_static([c.params for c in configs], {"max_regions": 3, "hof_capacity": 3}, 3, 4, 20)
    p = jax.tree.map(lambda *xs: jnp.stack(xs), *[iaes.make_params(c.params) for c in configs])
    _, (d, genomes, _) = jax.jit(jax.vmap(lambda q: scripted(iaes, q, static, epitopes, jnp.zeros(3), g)))(p)
    acted = 0
    for a, b, key in pairs:
        for field, values in [("genome", genomes), *d._asdict().items()]:
            np.testing.assert_array_equal(values[a], values[b], err_msg=f"{key} ({configs[a].params}): {field}")
        acted += int(np.asarray(d.promoted[a]).sum() > 0)
    assert acted == len(pairs)  # every run learned something
    assert np.asarray(d.region_evicted).any() and np.asarray(d.exhausted).any()


def test_with_no_more_generations_than_region_slots_nothing_is_evicted():
    """Finding: max_regions was flagged "acts only rarely" even where the run's generations cannot
    fill its slots (one region at most per generation), and C, read only by region eviction with
    hof_size = 1 and select = nearest, stayed "rare" there too."""
    base = {"epsilon": 0.3, "max_regions": 16, "hof_capacity": 1, "p_reeval": 0.5}
    config = configure("iaes", base)
    found = inert_parameters(config, generations=16)
    assert found["max_regions"].level == "inert"
    assert found["max_regions"].reason == "16 generations create at most 16 regions: all fit in 16 slots, none is evicted"
    assert {k for k, v in found.items() if v.level == "inert"} >= {"alpha", "C_cap", "use_concentration"}
    assert "max_regions" not in inert_parameters(config, generations=17)  # it may act: no flag
    assert inert_parameters(config, generations=17)["alpha"].level == "rare"
    assert inert_parameters(config)["max_regions"].level == "rare"  # generations not known
    g = 16
    rng = np.random.default_rng(7)
    epitopes = jnp.asarray(np.clip(rng.uniform(0, 1, (4, 4))[rng.integers(0, 4, g)] + rng.normal(0, 0.05, (g, 4)),
                                   0, 1), jnp.float32)
    configs = [config] + [configure("iaes", {**base, **change}) for change in ({"alpha": 0.9}, {"C_cap": 13.0})]
    static = iaes.make_static([c.params for c in configs], {"max_regions": 16, "hof_capacity": 1}, 3, 4, 20)
    p = jax.tree.map(lambda *xs: jnp.stack(xs), *[iaes.make_params(c.params) for c in configs])
    state, (d, genomes, _) = jax.jit(jax.vmap(lambda q: scripted(iaes, q, static, epitopes, jnp.zeros(3), g)))(p)
    assert int(np.asarray(d.created[0]).sum()) >= 2 and not np.asarray(d.region_evicted).any()
    assert not np.array_equal(state.regions.concentration[0], state.regions.concentration[1])  # eq. C acted
    for other in (1, 2):
        for field, values in [("genome", genomes), *d._asdict().items()]:
            np.testing.assert_array_equal(values[0], values[other], err_msg=f"{configs[other].params}: {field}")


# ----------------------------------------------------------------------------
# configuration errors


@pytest.mark.parametrize("name, overrides, message", [
    ("iaes", {"epsilon": 0.0}, "iaes: parameter 'epsilon': expected a number > 0, got 0.0"),
    ("iaes", {"epsilon": "-0.1"}, "iaes: parameter 'epsilon': expected a number > 0, got '-0.1'"),
    ("iaes-hof", {"sigma_max": 0.001}, "iaes-hof: parameter 'sigma_max': expected a number >= sigma_min (0.01)"),
    ("iaes-hof", {"hof_size": 9}, "iaes-hof: parameter 'hof_size': expected an integer <= hof_capacity (8)"),
    ("iaes", {"R_max": -1.0}, "iaes: parameter 'R_max': expected a number > 0, got -1.0"),
    ("iaes", {"p_reeval": 1.5}, "iaes: parameter 'p_reeval': expected a number >= 0 and <= 1, got 1.5"),
    ("iaes", {"lambda_ch": 2.5}, "iaes: parameter 'lambda_ch': expected an integer >= 1, got 2.5"),
    ("iaes", {"select": "best"}, "iaes: parameter 'select': expected one of nearest, stimulation, got 'best'"),
    ("iaes", {"reselect": "oldest"},
     "iaes: parameter 'reselect': expected one of concentration, window_mean, newest, got 'oldest'"),
    ("iaes", {"promoted_concentration": "mean"},
     "iaes: parameter 'promoted_concentration': expected one of C0, parent, got 'mean'"),
    ("iaes", {"degrade_min_window": 1}, "iaes: parameter 'degrade_min_window': expected an integer >= 2, got 1"),
    ("iaes", {"degrade_min_window": 1001}, "iaes: parameter 'degrade_min_window': expected an integer <= 1000"),
    ("iaes", {"espilon": 0.3}, "iaes: unknown parameter 'espilon': expected one of C0, C_cap, R_max"),
    ("one-plus-one", {"epsilon": 0.3}, "one-plus-one: unknown parameter 'epsilon'"),
    ("iaes", {"C_cap": 5.0}, "iaes: parameter 'C_cap': expected a number >= C0 (10)"),
    ("iaes", {"sigma_init": 8.0}, "iaes: parameter 'sigma_init': expected a number in [sigma_min, sigma_max]"),
])
def test_configuration_errors(name, overrides, message):
    with pytest.raises(ConfigError) as info:
        configure(name, overrides)
    assert str(info.value).startswith(message)


def test_unknown_algorithm():
    with pytest.raises(ConfigError, match="unknown algorithm 'iaes-plus': expected one of one-plus-one, iaes, iaes-hof"):
        configure("iaes-plus")


def test_presets_and_defaults():
    assert configure("iaes").params["hof_size"] == 1
    assert configure("iaes-hof").params["hof_size"] == 8
    assert configure("1+1").name == "one-plus-one"
    assert configure("iaes", {"C0": 4.0}).params["C_cap"] == 40.0
    assert dict(configure("iaes").capacities) == {"max_regions": 32, "hof_capacity": 8}
