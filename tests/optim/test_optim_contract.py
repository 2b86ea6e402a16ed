"""Contract every optimiser must meet; one subclass per algorithm."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from eha.optim import ALGORITHMS, VARIANTS, OptimResult, default_options, minimize


def sphere(X: np.ndarray) -> np.ndarray:
    return np.sum(X**2, axis=1)


def shifted_sphere(X: np.ndarray) -> np.ndarray:
    return np.sum((X - 0.3) ** 2, axis=1)


class OptimiserContract:
    """Properties shared by all algorithms; subclasses set ``algo``."""

    algo: str = ""
    # Sphere, d = 5 in [-5, 5]^5, 20 agents, 150 iterations: the published
    # algorithms reach 1e-7 (PSO) to 1e-16 (GSA, PSO-GSA); random search ~10.
    sphere_threshold: float = 1e-3

    # ----------------------------------------------------------- bounds
    # Each subclass runs this inherited test on its own instance; the test reads
    # only the class constant ``algo``, so differing executors are harmless.
    @settings(
        max_examples=60,
        deadline=None,
        derandomize=True,
        suppress_health_check=[HealthCheck.too_slow, HealthCheck.differing_executors],
    )
    @given(
        d=st.integers(1, 4),
        lows=st.lists(st.floats(-1e3, 1e3), min_size=4, max_size=4),
        widths=st.lists(st.floats(1e-3, 1e3), min_size=4, max_size=4),
        particles=st.integers(1, 12),
        iterations=st.integers(1, 6),
        seed=st.integers(0, 2**32 - 1),
        variant=st.sampled_from(VARIANTS),
        kind=st.sampled_from(["sphere", "some_inf", "constant", "all_inf", "nan"]),
    )
    def test_every_evaluated_position_is_inside_the_bounds(
        self, d, lows, widths, particles, iterations, seed, variant, kind
    ):
        low = np.array(lows[:d])
        high = low + np.array(widths[:d])
        mid = (low + high) / 2
        seen: list[np.ndarray] = []

        def fun(X):
            seen.append(X.copy())
            base = np.sum((X - mid) ** 2, axis=1)
            if kind == "some_inf":
                return np.where(X[:, 0] > mid[0], np.inf, base)
            if kind == "constant":
                return np.ones(len(X))
            if kind == "all_inf":
                return np.full(len(X), np.inf)
            if kind == "nan":
                return np.where(X[:, 0] > mid[0], np.nan, base)
            return base

        res = minimize(
            fun, np.column_stack([low, high]), self.algo, particles=particles,
            iterations=iterations, rng=seed, variant=variant, record_population=True,
        )
        assert len(seen) == iterations
        assert res.nfev == particles * iterations
        for X in seen:
            assert X.shape == (particles, d)
            assert np.all(np.isfinite(X))
            assert np.all(X >= low) and np.all(X <= high)
        np.testing.assert_array_equal(res.population, np.stack(seen))
        assert not np.any(np.isnan(res.population_costs))
        assert np.all(res.x >= low) and np.all(res.x <= high)

    # ---------------------------------------------------- reproducibility
    @pytest.mark.parametrize("variant", VARIANTS)
    def test_seeded_runs_are_bitwise_reproducible(self, variant):
        kw = dict(particles=8, iterations=15, variant=variant, record_population=True)
        bounds = [[-3, 3]] * 3
        a = minimize(shifted_sphere, bounds, self.algo, rng=123, **kw)
        b = minimize(shifted_sphere, bounds, self.algo, rng=123, **kw)
        c = minimize(shifted_sphere, bounds, self.algo, rng=np.random.default_rng(123), **kw)
        for other in (b, c):
            assert np.array_equal(a.population, other.population)
            assert np.array_equal(a.history, other.history)
            assert np.array_equal(a.x, other.x) and a.fun == other.fun
        d = minimize(shifted_sphere, bounds, self.algo, rng=124, **kw)
        assert not np.array_equal(a.population, d.population)

    def test_no_global_random_state(self):
        np.random.seed(7)
        before = np.random.get_state()[1].copy()
        minimize(sphere, [[-1, 1]] * 2, self.algo, particles=5, iterations=5, rng=0)
        assert np.array_equal(np.random.get_state()[1], before)

    def test_generator_is_advanced_in_place(self):
        g = np.random.default_rng(5)
        r1 = minimize(sphere, [[-1, 1]] * 2, self.algo, particles=5, iterations=5, rng=g)
        r2 = minimize(sphere, [[-1, 1]] * 2, self.algo, particles=5, iterations=5, rng=g)
        assert not np.array_equal(r1.history, r2.history) or not np.array_equal(r1.x, r2.x)

    # ------------------------------------------------------------ result
    @pytest.mark.parametrize("variant", VARIANTS)
    def test_history_is_monotone_and_ends_at_best(self, variant):
        res = minimize(shifted_sphere, [[-4, 4]] * 4, self.algo, particles=10,
                       iterations=40, rng=3, variant=variant, record_population=True)
        assert isinstance(res, OptimResult)
        assert res.history.shape == (40,)
        assert np.all(np.diff(res.history) <= 0)
        assert res.history[-1] == res.fun
        assert res.fun == shifted_sphere(res.x[None, :])[0]
        # best ever evaluated: the minimum over every recorded cost
        assert res.fun == res.population_costs.min()
        np.testing.assert_array_equal(res.history, np.minimum.accumulate(res.population_costs.min(axis=1)))
        assert res.nit == 40 and res.nfev == 400
        assert res.algo == self.algo and res.variant == variant
        assert variant in res.message and self.algo in res.message
        assert res.options == default_options(self.algo, variant)

    def test_population_not_recorded_by_default(self):
        res = minimize(sphere, [[-1, 1]], self.algo, particles=3, iterations=2, rng=0)
        assert res.population is None and res.population_costs is None

    def test_options_override_defaults_and_are_reported(self):
        name = next(iter(default_options(self.algo)))
        res = minimize(sphere, [[-1, 1]], self.algo, particles=3, iterations=2, rng=0, **{name: 0.7})
        assert res.options[name] == 0.7
        assert set(res.options) == set(default_options(self.algo))

    @pytest.mark.parametrize("variant", VARIANTS)
    def test_converges_on_sphere(self, variant):
        for seed in range(3):
            res = minimize(sphere, [[-5, 5]] * 5, self.algo, particles=20, iterations=150,
                           rng=seed, variant=variant)
            assert res.fun < self.sphere_threshold, (seed, res.fun)

    # ---------------------------------------------------------- callback
    def test_callback_sees_each_iteration_and_can_stop(self):
        states = []

        def cb(state):
            states.append(state)
            with pytest.raises(ValueError):
                state.positions[0, 0] = 1.0  # read-only
            return state.iteration == 4

        res = minimize(sphere, [[-2, 2]] * 2, self.algo, particles=6, iterations=10, rng=1,
                       callback=cb, record_population=True)
        assert [s.iteration for s in states] == [1, 2, 3, 4]
        assert res.nit == 4 and res.nfev == 24 and res.history.shape == (4,)
        assert res.population.shape == (4, 6, 2)
        assert "callback" in res.message
        assert states[-1].best_cost == res.fun
        assert states[-1].nfev == 24
        np.testing.assert_array_equal(states[2].positions, res.population[2])

    # ------------------------------------------------------------- inf
    @pytest.mark.parametrize("variant", VARIANTS)
    def test_infinite_and_nan_costs_do_not_spread(self, variant):
        def fun(X):
            c = sphere(X)
            c[X[:, 0] > 0.5] = np.inf
            c[X[:, 1] > 0.5] = np.nan
            return c

        res = minimize(fun, [[-1, 1]] * 3, self.algo, particles=12, iterations=30, rng=2,
                       variant=variant, record_population=True)
        assert np.all(np.isfinite(res.population))
        assert np.isfinite(res.fun) and res.fun == sphere(res.x[None])[0]
        assert not np.any(np.isnan(res.population_costs))

    @pytest.mark.parametrize("variant", VARIANTS)
    def test_all_infinite_costs(self, variant):
        res = minimize(lambda X: np.full(len(X), np.inf), [[-1, 1]] * 2, self.algo,
                       particles=5, iterations=5, rng=0, variant=variant, record_population=True)
        assert res.fun == np.inf and np.all(np.isfinite(res.population))
        assert res.x.shape == (2,)

    # ------------------------------------------------------- validation
    @pytest.mark.parametrize(
        ("kwargs", "match"),
        [
            (dict(particles=0), r"particles must be an integer >= 1, got 0"),
            (dict(particles=2.5), r"particles must be an integer >= 1"),
            (dict(particles=True), r"particles must be an integer >= 1"),
            (dict(iterations=0), r"iterations must be an integer >= 1, got 0"),
            (dict(iterations=-3), r"iterations must be an integer >= 1"),
            (dict(variant="matlab"), r"variant must be one of 'paper', 'reference_code', got 'matlab'"),
            (dict(bounds=[[0, 1], [5.0, 3.0]]), r"bounds\[1\]: lower bound 5.0 must be below upper bound 3.0"),
            (dict(bounds=[[0, 1], [2.0, 2.0]]), r"bounds\[1\]: lower bound 2.0 must be below"),
            (dict(bounds=[[np.nan, 1]]), r"bounds\[0\].*finite"),
            (dict(bounds=[[0, np.inf]]), r"bounds\[0\].*finite"),
            (dict(bounds=[0, 1]), r"bounds must have shape \(d, 2\)"),
            (dict(rng=None), r"rng must be an int seed or a numpy.random.Generator"),
            (dict(rng=1.5), r"rng must be an int seed"),
            (dict(no_such_option=1.0), r"unknown option.*'no_such_option'.*valid options are"),
        ],
    )
    def test_bad_arguments_raise_value_error(self, kwargs, match):
        args = dict(bounds=[[0, 1], [0, 1]], particles=4, iterations=3, rng=0)
        args.update(kwargs)
        bounds = args.pop("bounds")
        with pytest.raises(ValueError, match=match):
            minimize(sphere, bounds, self.algo, **args)

    def test_bad_option_value_raises(self):
        name = next(iter(default_options(self.algo)))
        with pytest.raises(ValueError, match=rf"option {name} must be"):
            minimize(sphere, [[0, 1]], self.algo, particles=2, iterations=2, rng=0, **{name: np.nan})

    def test_bad_objective_output_raises(self):
        with pytest.raises(ValueError, match=r"fun must return 4 costs"):
            minimize(lambda X: np.zeros(3), [[0, 1]], self.algo, particles=4, iterations=2, rng=0)

    def test_unknown_algo(self):
        with pytest.raises(ValueError, match=r"algo must be one of 'pso', 'gsa', 'psogsa', got 'foo'"):
            minimize(sphere, [[0, 1]], "foo", particles=2, iterations=2, rng=0)
        with pytest.raises(ValueError, match=r"algo must be one of"):
            default_options("foo")


class TestPSO(OptimiserContract):
    algo = "pso"


class TestGSA(OptimiserContract):
    algo = "gsa"


class TestPSOGSA(OptimiserContract):
    algo = "psogsa"


def test_every_algorithm_has_a_contract_subclass():
    assert {c.algo for c in OptimiserContract.__subclasses__()} == set(ALGORITHMS)
