"""Contract every optimiser must meet; one subclass per algorithm."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from eha.optim import ALGORITHMS, VARIANTS, OptimResult, default_options, min_particles, minimize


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

    def n(self, particles: int) -> int:
        """``particles``, or the algorithm's minimum when that is larger (DE 5, CMA-ES 4)."""
        return max(particles, min_particles(self.algo))

    def expected_nit(self, kind: str, iterations: int) -> int:
        """Iterations a full run makes on the bounds test's objective ``kind``; every
        algorithm spends the whole budget unless a subclass states its deviation."""
        return iterations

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
        particles = self.n(particles)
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
        nit = self.expected_nit(kind, iterations)
        assert len(seen) == nit and res.nit == nit
        assert res.nfev == particles * nit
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
        res = minimize(sphere, [[-1, 1]], self.algo, particles=self.n(3), iterations=2, rng=0)
        assert res.population is None and res.population_costs is None

    def test_too_few_particles_raise(self):
        low = min_particles(self.algo)
        if low == 1:
            pytest.skip("any particles >= 1 run")
        with pytest.raises(ValueError, match=rf"particles must be an integer >= {low} for algo '{self.algo}'"):
            minimize(sphere, [[-1, 1]] * 2, self.algo, particles=low - 1, iterations=2, rng=0)
        assert minimize(sphere, [[-1, 1]] * 2, self.algo, particles=low, iterations=2, rng=0).nfev == 2 * low

    def test_options_override_defaults_and_are_reported(self):
        if not default_options(self.algo):
            pytest.skip("the algorithm has no constants")
        name = next(iter(default_options(self.algo)))
        res = minimize(sphere, [[-1, 1]], self.algo, particles=self.n(3), iterations=2, rng=0, **{name: 0.7})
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
        args = dict(bounds=[[0, 1], [0, 1]], particles=self.n(4), iterations=3, rng=0)
        args.update(kwargs)
        bounds = args.pop("bounds")
        with pytest.raises(ValueError, match=match):
            minimize(sphere, bounds, self.algo, **args)

    def test_bad_option_value_raises(self):
        if not default_options(self.algo):
            pytest.skip("the algorithm has no constants")
        name = next(iter(default_options(self.algo)))
        with pytest.raises(ValueError, match=rf"option {name} must be"):
            minimize(sphere, [[0, 1]], self.algo, particles=self.n(2), iterations=2, rng=0, **{name: np.nan})

    def test_bad_objective_output_raises(self):
        n = self.n(4)
        with pytest.raises(ValueError, match=rf"fun must return {n} costs"):
            minimize(lambda X: np.zeros(n - 1), [[0, 1]], self.algo, particles=n, iterations=2, rng=0)

    def test_objective_errors_propagate_unchanged(self):
        def fun(X):
            raise TypeError("objective broke")

        with pytest.raises(TypeError, match="objective broke"):
            minimize(fun, [[0, 1]] * 2, self.algo, particles=self.n(4), iterations=3, rng=0)

    def test_unknown_algo(self):
        listed = ", ".join(repr(a) for a in ALGORITHMS)
        with pytest.raises(ValueError, match=rf"algo must be one of {listed}, got 'foo'"):
            minimize(sphere, [[0, 1]], "foo", particles=2, iterations=2, rng=0)
        with pytest.raises(ValueError, match=r"algo must be one of"):
            default_options("foo")


class TestPSO(OptimiserContract):
    algo = "pso"


class TestGSA(OptimiserContract):
    algo = "gsa"


class TestPSOGSA(OptimiserContract):
    algo = "psogsa"


class TestDE(OptimiserContract):
    """scipy's differential evolution. Stated deviation: with all costs of the population
    finite and equal (the constant objective), scipy's convergence test (std <= atol +
    tol |mean|, here 0 <= 0) ends the run after the first generation."""

    algo = "de"

    def expected_nit(self, kind, iterations):
        return min(iterations, 2) if kind == "constant" else iterations

    def test_one_batch_of_particles_per_iteration_as_scipy_counts(self, monkeypatch):
        import scipy.optimize

        calls = []
        real = scipy.optimize.differential_evolution

        def spy(func, bounds, **kw):
            res = real(func, bounds, **kw)
            calls.append((kw, res))
            return res

        monkeypatch.setattr(scipy.optimize, "differential_evolution", spy)  # de imports it when it runs
        sizes = []
        res = minimize(lambda X: (sizes.append(len(X)), sphere(X))[1], [[-2, 2]] * 4, "de",
                       particles=7, iterations=12, rng=0)
        (kw, scipy_res), = calls
        assert sizes == [7] * 12 and res.nfev == 84 and res.nit == 12
        # scipy counts a vectorized call as one evaluation; maxiter generations after the
        # initial population; no polish, so nothing beyond the budget
        assert scipy_res.nfev == 12 and scipy_res.nit == 11 == kw["maxiter"]
        assert kw["polish"] is False and kw["vectorized"] is True and kw["updating"] == "deferred"
        assert kw["init"].shape == (7, 4) and kw["tol"] == 0.0 and kw["atol"] == 0.0
        assert res.fun == scipy_res.fun

    def test_scipy_default_tol_may_stop_early_and_nfev_counts_it(self):
        def plateau(X):
            return 1.0 + 1e-3 * np.sum(X**2, axis=1)  # costs within 1 % of each other

        res = minimize(plateau, [[-1, 1]] * 3, "de", particles=10, iterations=30, rng=0, tol=0.01)
        assert res.nit < 30 and res.nfev == 10 * res.nit and res.history.shape == (res.nit,)
        assert "converged" in res.message
        full = minimize(plateau, [[-1, 1]] * 3, "de", particles=10, iterations=30, rng=0)
        assert full.nit == 30 and full.nfev == 300 and full.fun <= res.fun

    def test_all_diverged_population_is_re_evaluated_within_the_budget(self):
        res = minimize(lambda X: np.full(len(X), np.inf), [[-1, 1]] * 2, "de", particles=5,
                       iterations=6, rng=0, record_population=True)
        assert res.nit == 6 and res.nfev == 30
        assert np.array_equal(res.population[0], res.population[1])  # scipy's repeat
        assert "re-evaluated" in res.message

    def test_mutation_range_is_checked(self):
        with pytest.raises(ValueError, match="mutation_min .* must be <= mutation_max"):
            minimize(sphere, [[0, 1]] * 2, "de", particles=5, iterations=2, rng=0, mutation_min=1.5)

    def test_first_population_is_a_latin_hypercube(self):
        res = minimize(sphere, [[0, 10]] * 3, "de", particles=8, iterations=1, rng=4, record_population=True)
        cells = np.floor(res.population[0] / 10 * 8)
        assert all(sorted(cells[:, k]) == list(range(8)) for k in range(3))


class TestCMAES(OptimiserContract):
    """The ``cmaes`` package's CMA-ES on the box normalised to [0, 1]^d."""

    algo = "cmaes"

    def test_starts_at_the_centre_with_sigma0_of_the_box(self):
        res = minimize(sphere, [[0, 100], [-1, 1]], "cmaes", particles=400, iterations=1, rng=0,
                       record_population=True)
        z = (res.population[0] - [0, -1]) / [100, 2]
        assert np.allclose(z.mean(axis=0), 0.5, atol=0.03)
        # resampled inside the box, i.e. a normal truncated at +-2 sigma0: std 0.88 sigma0
        assert np.allclose(z.std(axis=0), 0.88 * 0.25, rtol=0.1)
        small = minimize(sphere, [[0, 100], [-1, 1]], "cmaes", particles=400, iterations=1, rng=0,
                         record_population=True, sigma0=0.05)
        assert np.allclose(((small.population[0] - [0, -1]) / [100, 2]).std(axis=0), 0.05, rtol=0.15)

    def test_one_dimension_runs(self):
        res = minimize(lambda X: (X[:, 0] - 0.3) ** 2, [[-1, 1]], "cmaes", particles=6, iterations=60, rng=1)
        assert res.fun < 1e-8


class TestRandom(OptimiserContract):
    """Uniform random search; nothing is learnt, so the sphere test only asks for ~ the best
    of 3000 points in 5-D."""

    algo = "random"
    sphere_threshold = 10.0

    def test_every_iteration_is_a_fresh_latin_hypercube(self):
        res = minimize(sphere, [[0, 10]] * 3, "random", particles=8, iterations=5, rng=4, record_population=True)
        for pop in res.population:
            cells = np.floor(pop / 10 * 8)
            assert all(sorted(cells[:, k]) == list(range(8)) for k in range(3))
        assert not np.array_equal(res.population[0], res.population[1])


def test_every_algorithm_has_a_contract_subclass():
    assert {c.algo for c in OptimiserContract.__subclasses__()} == set(ALGORITHMS)
