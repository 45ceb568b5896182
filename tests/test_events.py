"""The one definition of an event (jaxcollab.studies.events) on hand-made series: the
hysteresis, the onset dates, and the same answer under jit and vmap as on the host."""

import jax
import jax.numpy as jnp
import numpy as np

from jaxcollab.studies import events

TS = 1e-3
GAP = int(round(events.GAP / TS))


_detect = jax.jit(events.detect, static_argnums=2)


def detect(a, ramping=None):
    a = np.asarray(a, float)
    ramping = np.zeros(a.size, bool) if ramping is None else np.asarray(ramping, bool)
    act, deact = _detect(a, ramping, TS)
    return list(np.flatnonzero(act)), list(np.flatnonzero(deact))


def test_round_off_flicker_is_no_event():
    flicker = np.ones(200)
    flicker[[10, 11, 50, 120]] = 1 - 2e-7
    assert detect(flicker) == ([], [])
    assert detect(np.ones(100) - 1e-7) == ([], []), "never below 1 - A_ON"


def test_hysteresis_counts_one_event_per_crossing_pair():
    a = np.ones(400)
    a[100:] = 1 - 2e-3  # active
    a[150:160] = 1 - 5e-4  # back inside the band, not free: still the same activation
    a[200:] = 1  # free again
    a[300:] = 0.5  # a second activation
    acts, deacts = detect(a)
    assert acts == [100, 300] and deacts == [200]


def test_activation_is_dated_where_a_first_leaves_one():
    """Single samples back at 1 amid flicker as a leaves 1 do not move the date."""
    a = np.ones(300)
    a[100:] = 1 - np.geomspace(2e-7, 0.1, 200)
    a[[103, 106, 110]] = 1.0  # float32 round-off as the quintic leaves 1
    assert detect(a)[0] == [100]


def test_an_early_flicker_ended_by_a_gap_at_one_is_not_the_onset():
    a = np.ones(1000)
    a[100] = 1 - 1e-7  # a flicker, then GAP and more at exactly 1
    a[100 + GAP + 50 :] = 0.5
    assert detect(a)[0] == [100 + GAP + 50]
    a[100 + GAP - 10 : 100 + GAP - 8] = 1 - 1e-7  # a gap shorter than GAP joins them
    a[100 + GAP + 40 :] = 0.5
    assert detect(a)[0] == [100]


def test_deactivation_is_dated_at_the_start_of_its_ramp():
    n = 600
    a, ramping = np.ones(n), np.zeros(n, bool)
    a[50:] = 0.3  # active from 50
    ramping[200:400] = True  # an Eq. (21) ramp: a rises back to 1 by 400
    a[200:400] = 0.3 + 0.7 * np.linspace(0, 1, 200) ** 2
    a[400:] = 1
    assert detect(a, ramping) == ([50], [200])
    # The ramp ends inside the band: a drops back (the paper's a_start = a_r) and a
    # second ramp starts at once, the two runs contiguous: two activations, two
    # deactivations, the second dated where it started, not where the first did.
    a[400:] = 0.7
    ramping[400:550] = True
    a[400:550] = 0.7 + 0.3 * np.linspace(0, 1, 150)
    a[550:] = 1
    assert detect(a, ramping) == ([50, 400], [200, 400])


def test_a_ramp_that_is_cancelled_is_no_deactivation():
    a, ramping = np.full(500, 0.4), np.zeros(500, bool)
    a[:10] = 1
    ramping[100:150] = True
    a[100:150] = 0.4 + 0.3 * np.linspace(0, 1, 50)  # then cancelled: back to a_r
    assert detect(a, ramping) == ([10], [])


def test_a_return_to_one_with_no_ramp_is_dated_where_it_happens():
    a = np.ones(300)
    a[50:200] = 0.5
    assert detect(a) == ([50], [200])


def test_same_events_under_jit_and_vmap():
    rng = np.random.default_rng(0)
    low = np.repeat(rng.uniform(size=(3, 40)) < 0.5, 50, axis=1)  # 40 blocks of 50 samples
    a = np.where(
        low, rng.uniform(0.2, 0.99, (3, 2000)), 1 - (rng.uniform(size=(3, 2000)) < 0.1) * 1e-7
    )
    ramping = np.repeat(rng.uniform(size=(3, 200)) < 0.5, 10, axis=1)
    f = jax.jit(jax.vmap(lambda a, r: events.detect(a, r, TS)))
    got = f(jnp.asarray(a), jnp.asarray(ramping))
    for k in range(3):
        want = events.detect(a[k], ramping[k], TS)
        assert int(np.sum(want[0])) > 2 and int(np.sum(want[1])) > 2
        for g, w in zip(got, want):
            np.testing.assert_array_equal(np.asarray(g[k]), np.asarray(w))


def test_merged_reads_the_base_directions():
    n = 10
    a = np.ones((n, 6))
    a[3:, 2] = 0.0  # vz: never shared with the base (Eq. 6)
    a[5:, 5] = 0.5  # wz
    ramping = np.zeros((n, 2, 6), bool)
    ramping[7:, 1, 3] = True  # wx: not a base direction
    ramping[8:, 0, 1] = True  # vy of constraint 0
    m, r = events.merged(a, ramping)
    np.testing.assert_array_equal(m, np.r_[np.ones(5), np.full(5, 0.5)])
    np.testing.assert_array_equal(r, np.arange(n) >= 8)
    a_each = np.ones((n, 2, 6))
    a_each[4:, 1, 0] = 0.25
    m, r = events.merged(a_each, ramping, constraint=1)
    np.testing.assert_array_equal(m, np.where(np.arange(n) >= 4, 0.25, 1.0))
    assert not np.any(r), "only constraint 1's ramps, on base directions"
